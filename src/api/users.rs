//! Users: admins create them and set their roles.

use axum::extract::State;
use axum::http::StatusCode;
use axum::Json;
use serde::Deserialize;
use utoipa::ToSchema;

use super::auth::{check_password_strength, hash_password, Auth};
use super::error::{ApiError, ApiResult, ErrorBody};
use super::extract::{ApiJson, ApiPath, ApiQuery};
use super::{validate, AppState};
use crate::store::users::{Role, User};
use crate::store::{Page, PageQuery};

#[derive(Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct NewUser {
    /// Letters, digits, `.`, `-`, `_`; 2 to 64 characters.
    pub username: String,
    pub display_name: String,
    pub role: Role,
    /// At least 10 characters.
    pub password: String,
}

#[derive(Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct UserChange {
    pub display_name: Option<String>,
    pub role: Option<Role>,
    pub disabled: Option<bool>,
    /// A new password, set by the admin.
    pub password: Option<String>,
}

fn check_username(name: &str) -> ApiResult<()> {
    let ok_chars = name
        .chars()
        .all(|c| c.is_ascii_alphanumeric() || matches!(c, '.' | '-' | '_'));
    if !(2..=64).contains(&name.len()) || !ok_chars {
        return Err(ApiError::invalid(
            "username",
            "2 to 64 letters, digits, '.', '-' or '_'",
        ));
    }
    Ok(())
}

/// All users (admin).
#[utoipa::path(get, path = "/api/users", tag = "users", params(PageQuery),
    responses((status = 200, body = Page<User>), (status = 401, body = ErrorBody),
              (status = 403, body = ErrorBody)))]
pub async fn list(
    State(state): State<AppState>,
    auth: Auth,
    ApiQuery(page): ApiQuery<PageQuery>,
) -> ApiResult<Json<Page<User>>> {
    auth.require(Role::Admin)?;
    Ok(Json(state.store.list_users(page).await?))
}

/// Create a user (admin).
#[utoipa::path(post, path = "/api/users", tag = "users", request_body = NewUser,
    responses((status = 201, body = User), (status = 401, body = ErrorBody),
              (status = 403, body = ErrorBody), (status = 409, body = ErrorBody),
              (status = 422, body = ErrorBody)))]
pub async fn create(
    State(state): State<AppState>,
    auth: Auth,
    ApiJson(req): ApiJson<NewUser>,
) -> ApiResult<(StatusCode, Json<User>)> {
    auth.require(Role::Admin)?;
    check_username(&req.username)?;
    let display = validate::name("display_name", &req.display_name)?;
    check_password_strength("password", &req.password)?;
    let hash = hash_password(req.password).await?;
    let user = state
        .store
        .create_user(&req.username, display, req.role, &hash)
        .await?;
    state
        .audit_user(&auth.user, "user.create", Some("user"), Some(user.id), None)
        .await;
    Ok((StatusCode::CREATED, Json(user)))
}

/// One user (admin, or the user themself).
#[utoipa::path(get, path = "/api/users/{id}", tag = "users", params(("id" = i64, Path)),
    responses((status = 200, body = User), (status = 401, body = ErrorBody),
              (status = 403, body = ErrorBody), (status = 404, body = ErrorBody)))]
pub async fn get(
    State(state): State<AppState>,
    auth: Auth,
    ApiPath(id): ApiPath<i64>,
) -> ApiResult<Json<User>> {
    if auth.user.id != id {
        auth.require(Role::Admin)?;
    }
    Ok(Json(state.store.user(id).await?))
}

/// Change a user's name, role, password or whether they may log in (admin).
#[utoipa::path(patch, path = "/api/users/{id}", tag = "users", params(("id" = i64, Path)),
    request_body = UserChange,
    responses((status = 200, body = User), (status = 401, body = ErrorBody),
              (status = 403, body = ErrorBody), (status = 404, body = ErrorBody),
              (status = 409, body = ErrorBody), (status = 422, body = ErrorBody)))]
pub async fn update(
    State(state): State<AppState>,
    auth: Auth,
    ApiPath(id): ApiPath<i64>,
    ApiJson(req): ApiJson<UserChange>,
) -> ApiResult<Json<User>> {
    auth.require(Role::Admin)?;
    let display = req
        .display_name
        .as_deref()
        .map(|d| validate::name("display_name", d))
        .transpose()?;
    let target = state.store.user(id).await?;
    if id == auth.user.id
        && (req.disabled == Some(true) || req.role.is_some_and(|r| r != Role::Admin))
    {
        return Err(ApiError::conflict(
            "you cannot disable or demote yourself; ask another admin",
        ));
    }
    let loses_admin = target.role == Role::Admin
        && !target.disabled
        && (req.disabled == Some(true) || req.role.is_some_and(|r| r != Role::Admin));
    if loses_admin && state.store.count_active_admins().await? <= 1 {
        return Err(ApiError::conflict(
            "this is the last active admin: make another admin first",
        ));
    }
    let hash = match req.password {
        Some(p) => {
            check_password_strength("password", &p)?;
            Some(hash_password(p).await?)
        }
        None => None,
    };
    let user = state
        .store
        .update_user(id, display, req.role, req.disabled, hash.as_deref())
        .await?;
    state
        .audit_user(&auth.user, "user.update", Some("user"), Some(id), None)
        .await;
    Ok(Json(user))
}
