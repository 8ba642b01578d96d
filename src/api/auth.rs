//! Who is asking: browser log-ins (an HttpOnly, SameSite=Strict cookie), personal API
//! tokens (Bearer) for scripts, roles, and login rate limiting.

use std::num::NonZeroU32;

use argon2::password_hash::{rand_core::OsRng, PasswordHash, SaltString};
use argon2::{Argon2, PasswordHasher, PasswordVerifier};
use axum::extract::{FromRequestParts, State};
use axum::http::request::Parts;
use axum::http::{header, HeaderMap, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use axum_extra::extract::cookie::{Cookie, CookieJar, SameSite};
use governor::{DefaultKeyedRateLimiter, Quota, RateLimiter};
use rand::RngCore;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use utoipa::ToSchema;

use super::error::{ApiError, ApiResult, ErrorBody};
use super::extract::{ApiJson, ApiPath};
use super::AppState;
use crate::store::users::{ApiToken, Credential, Role, User};
use crate::store::Millis;

pub const SESSION_COOKIE: &str = "rehab_session";
/// A browser log-in lasts a working day.
const SESSION_HOURS: i64 = 12;
pub const MIN_PASSWORD_LEN: usize = 10;

/// The authenticated caller.
#[derive(Clone, Debug)]
pub struct Auth {
    pub user: User,
    pub credential: Credential,
}

impl Auth {
    /// Refuses callers below `role` (reviewer < therapist < admin).
    pub fn require(&self, role: Role) -> ApiResult<()> {
        if self.user.role >= role {
            Ok(())
        } else {
            Err(ApiError::forbidden(format!(
                "this needs the {} role; you are a {}",
                role.as_str(),
                self.user.role.as_str()
            )))
        }
    }
}

pub fn hash_secret(secret: &str) -> Vec<u8> {
    Sha256::digest(secret.as_bytes()).to_vec()
}

/// 32 random bytes as hex, with a prefix that says what it is.
pub fn new_secret(prefix: &str) -> String {
    let mut bytes = [0u8; 32];
    rand::rngs::OsRng.fill_bytes(&mut bytes);
    format!("{prefix}{}", hex::encode(bytes))
}

/// argon2id with the crate's default (OWASP) parameters, off the async threads.
pub async fn hash_password(password: String) -> ApiResult<String> {
    tokio::task::spawn_blocking(move || {
        let salt = SaltString::generate(&mut OsRng);
        Argon2::default()
            .hash_password(password.as_bytes(), &salt)
            .map(|h| h.to_string())
            .map_err(|e| ApiError::internal(format!("password hashing: {e}")))
    })
    .await
    .map_err(|e| ApiError::internal(e.to_string()))?
}

pub async fn verify_password(password: String, hash: String) -> bool {
    tokio::task::spawn_blocking(move || {
        PasswordHash::new(&hash)
            .map(|h| {
                Argon2::default()
                    .verify_password(password.as_bytes(), &h)
                    .is_ok()
            })
            .unwrap_or(false)
    })
    .await
    .unwrap_or(false)
}

pub fn check_password_strength(field: &str, password: &str) -> ApiResult<()> {
    if password.chars().count() < MIN_PASSWORD_LEN {
        return Err(ApiError::invalid(
            field,
            format!("use at least {MIN_PASSWORD_LEN} characters"),
        ));
    }
    Ok(())
}

impl FromRequestParts<AppState> for Auth {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, state: &AppState) -> Result<Self, ApiError> {
        let (secret, is_cookie) = match bearer(&parts.headers) {
            Some(token) => (token.to_owned(), false),
            None => {
                let jar = CookieJar::from_headers(&parts.headers);
                match jar.get(SESSION_COOKIE) {
                    Some(c) => (c.value().to_owned(), true),
                    None => return Err(ApiError::unauthenticated()),
                }
            }
        };
        match state
            .store
            .user_for_secret(&hash_secret(&secret), is_cookie)
            .await?
        {
            Some((user, credential)) => Ok(Self { user, credential }),
            None => Err(ApiError::unauthenticated()),
        }
    }
}

fn bearer(headers: &HeaderMap) -> Option<&str> {
    headers
        .get(header::AUTHORIZATION)?
        .to_str()
        .ok()?
        .strip_prefix("Bearer ")
        .map(str::trim)
}

/// Attempts per username: a burst of 5, then one every 12 s.
pub fn login_limiter() -> DefaultKeyedRateLimiter<String> {
    let per_12s = Quota::with_period(std::time::Duration::from_secs(12))
        .unwrap_or_else(|| Quota::per_minute(NonZeroU32::MIN));
    RateLimiter::keyed(per_12s.allow_burst(NonZeroU32::new(5).unwrap_or(NonZeroU32::MIN)))
}

#[derive(Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct LoginRequest {
    pub username: String,
    pub password: String,
}

#[derive(Serialize, ToSchema)]
pub struct Me {
    pub user: User,
    /// `cookie` or `token`.
    pub via: String,
}

/// Log in: sets the session cookie.
#[utoipa::path(post, path = "/api/auth/login", tag = "auth", request_body = LoginRequest,
    responses((status = 200, body = Me), (status = 401, body = ErrorBody),
              (status = 422, body = ErrorBody), (status = 429, body = ErrorBody)))]
pub async fn login(
    State(state): State<AppState>,
    jar: CookieJar,
    ApiJson(req): ApiJson<LoginRequest>,
) -> Result<(CookieJar, axum::Json<Me>), Response> {
    let key = req.username.to_lowercase();
    if let Err(not_until) = state.login_limiter.check_key(&key) {
        let wait = not_until
            .wait_time_from(governor::clock::Clock::now(
                &governor::clock::DefaultClock::default(),
            ))
            .as_secs()
            .max(1);
        let mut response = ApiError::new(
            StatusCode::TOO_MANY_REQUESTS,
            "rate_limited",
            format!("too many log-in attempts for this user; try again in {wait} s"),
        )
        .into_response();
        if let Ok(v) = HeaderValue::from_str(&wait.to_string()) {
            response.headers_mut().insert(header::RETRY_AFTER, v);
        }
        return Err(response);
    }
    let found = state
        .store
        .user_by_name(&req.username)
        .await
        .map_err(|e| ApiError::from(e).into_response())?;
    let (user, hash) = match found {
        Some((user, hash)) if !user.disabled => (user, hash),
        _ => {
            // Same work as a real check, so timing does not tell which names exist.
            let _ = verify_password(req.password, state.dummy_hash.clone()).await;
            state
                .audit_anonymous("auth.login_failed", &req.username)
                .await;
            return Err(wrong_login().into_response());
        }
    };
    if !verify_password(req.password, hash).await {
        state
            .audit_anonymous("auth.login_failed", &req.username)
            .await;
        return Err(wrong_login().into_response());
    }
    let secret = new_secret("");
    let expires = Millis(Millis::now().0 + SESSION_HOURS * 3_600_000);
    state
        .store
        .create_auth_session(user.id, &hash_secret(&secret), expires)
        .await
        .map_err(|e| ApiError::from(e).into_response())?;
    state
        .audit_user(&user, "auth.login", None, None, None)
        .await;
    let cookie = Cookie::build((SESSION_COOKIE, secret))
        .http_only(true)
        .same_site(SameSite::Strict)
        .path("/")
        .max_age(time::Duration::hours(SESSION_HOURS))
        .build();
    Ok((
        jar.add(cookie),
        axum::Json(Me {
            user,
            via: "cookie".into(),
        }),
    ))
}

fn wrong_login() -> ApiError {
    ApiError::new(
        StatusCode::UNAUTHORIZED,
        "wrong_login",
        "the username or the password is wrong",
    )
}

/// Log out: ends this browser log-in.
#[utoipa::path(post, path = "/api/auth/logout", tag = "auth",
    responses((status = 204), (status = 401, body = ErrorBody)))]
pub async fn logout(
    State(state): State<AppState>,
    auth: Auth,
    jar: CookieJar,
) -> ApiResult<(CookieJar, StatusCode)> {
    if let Some(c) = jar.get(SESSION_COOKIE) {
        state
            .store
            .delete_auth_session(&hash_secret(c.value()))
            .await?;
    }
    state
        .audit_user(&auth.user, "auth.logout", None, None, None)
        .await;
    Ok((
        jar.remove(Cookie::build(SESSION_COOKIE).path("/")),
        StatusCode::NO_CONTENT,
    ))
}

/// Who am I.
#[utoipa::path(get, path = "/api/auth/me", tag = "auth",
    responses((status = 200, body = Me), (status = 401, body = ErrorBody)))]
pub async fn me(auth: Auth) -> axum::Json<Me> {
    axum::Json(Me {
        via: match auth.credential {
            Credential::Cookie => "cookie".into(),
            Credential::Token { .. } => "token".into(),
        },
        user: auth.user,
    })
}

#[derive(Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct PasswordChange {
    pub current_password: String,
    pub new_password: String,
}

/// Change my password (ends my browser log-ins).
#[utoipa::path(post, path = "/api/auth/password", tag = "auth", request_body = PasswordChange,
    responses((status = 204), (status = 401, body = ErrorBody), (status = 422, body = ErrorBody)))]
pub async fn change_password(
    State(state): State<AppState>,
    auth: Auth,
    ApiJson(req): ApiJson<PasswordChange>,
) -> ApiResult<StatusCode> {
    check_password_strength("new_password", &req.new_password)?;
    let hash = state.store.password_hash(auth.user.id).await?;
    if !verify_password(req.current_password, hash).await {
        return Err(ApiError::invalid(
            "current_password",
            "this is not your current password",
        ));
    }
    let new_hash = hash_password(req.new_password).await?;
    state
        .store
        .update_user(auth.user.id, None, None, None, Some(&new_hash))
        .await?;
    state
        .audit_user(
            &auth.user,
            "auth.password_changed",
            Some("user"),
            Some(auth.user.id),
            None,
        )
        .await;
    Ok(StatusCode::NO_CONTENT)
}

#[derive(Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct NewToken {
    /// What the token is for, e.g. "nightly export".
    pub name: String,
}

#[derive(Serialize, ToSchema)]
pub struct CreatedToken {
    #[serde(flatten)]
    pub token: ApiToken,
    /// Shown once: send it as `Authorization: Bearer <secret>`.
    pub secret: String,
}

/// My API tokens.
#[utoipa::path(get, path = "/api/auth/tokens", tag = "auth",
    responses((status = 200, body = Vec<ApiToken>), (status = 401, body = ErrorBody)))]
pub async fn list_tokens(
    State(state): State<AppState>,
    auth: Auth,
) -> ApiResult<axum::Json<Vec<ApiToken>>> {
    Ok(axum::Json(state.store.list_api_tokens(auth.user.id).await?))
}

/// Create an API token for scripts.
#[utoipa::path(post, path = "/api/auth/tokens", tag = "auth", request_body = NewToken,
    responses((status = 201, body = CreatedToken), (status = 401, body = ErrorBody),
              (status = 422, body = ErrorBody)))]
pub async fn create_token(
    State(state): State<AppState>,
    auth: Auth,
    ApiJson(req): ApiJson<NewToken>,
) -> ApiResult<(StatusCode, axum::Json<CreatedToken>)> {
    let name = super::validate::name("name", &req.name)?;
    let secret = new_secret("rc_");
    let token = state
        .store
        .create_api_token(auth.user.id, name, &hash_secret(&secret))
        .await?;
    state
        .audit_user(
            &auth.user,
            "auth.token_created",
            Some("token"),
            Some(token.id),
            None,
        )
        .await;
    Ok((
        StatusCode::CREATED,
        axum::Json(CreatedToken { token, secret }),
    ))
}

/// Revoke one of my API tokens (not the one this request uses).
#[utoipa::path(delete, path = "/api/auth/tokens/{id}", tag = "auth",
    params(("id" = i64, Path)),
    responses((status = 200, body = ApiToken), (status = 401, body = ErrorBody),
              (status = 404, body = ErrorBody), (status = 409, body = ErrorBody)))]
pub async fn revoke_token(
    State(state): State<AppState>,
    auth: Auth,
    ApiPath(id): ApiPath<i64>,
) -> ApiResult<axum::Json<ApiToken>> {
    if auth.credential == (Credential::Token { id }) {
        return Err(ApiError::conflict(
            "this request is authenticated with that token; revoke it with another",
        ));
    }
    let token = state.store.revoke_api_token(auth.user.id, id).await?;
    state
        .audit_user(
            &auth.user,
            "auth.token_revoked",
            Some("token"),
            Some(id),
            None,
        )
        .await;
    Ok(axum::Json(token))
}
