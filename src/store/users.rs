//! Users, their browser log-ins and their personal API tokens. Secrets never reach the
//! database: passwords as argon2id hashes, tokens and cookies as SHA-256 digests.

use serde::{Deserialize, Serialize};
use sqlx::FromRow;
use utoipa::ToSchema;

use super::{Millis, Page, PageQuery, Store, StoreError};

#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum Role {
    /// Reads everything, changes nothing.
    Reviewer,
    /// Treats patients: records, programmes, the device.
    Therapist,
    /// Everything a therapist does, plus users.
    Admin,
}

impl Role {
    pub fn as_str(&self) -> &'static str {
        match self {
            Self::Admin => "admin",
            Self::Therapist => "therapist",
            Self::Reviewer => "reviewer",
        }
    }

    pub fn parse(text: &str) -> Option<Self> {
        match text {
            "admin" => Some(Self::Admin),
            "therapist" => Some(Self::Therapist),
            "reviewer" => Some(Self::Reviewer),
            _ => None,
        }
    }
}

#[derive(Clone, Debug, Serialize, ToSchema)]
pub struct User {
    pub id: i64,
    pub username: String,
    pub display_name: String,
    pub role: Role,
    pub disabled: bool,
    #[schema(value_type = String, format = DateTime)]
    pub created_at: Millis,
}

#[derive(FromRow)]
struct UserRow {
    id: i64,
    username: String,
    display_name: String,
    role: String,
    password_hash: String,
    disabled: bool,
    created_at: Millis,
}

impl UserRow {
    fn into_user(self) -> Result<(User, String), StoreError> {
        let role = Role::parse(&self.role)
            .ok_or_else(|| StoreError::Corrupt(format!("user role {:?}", self.role)))?;
        Ok((
            User {
                id: self.id,
                username: self.username,
                display_name: self.display_name,
                role,
                disabled: self.disabled,
                created_at: self.created_at,
            },
            self.password_hash,
        ))
    }
}

const USER_COLUMNS: &str = "id, username, display_name, role, password_hash, disabled, created_at";

#[derive(Clone, Debug, Serialize, ToSchema)]
pub struct ApiToken {
    pub id: i64,
    pub name: String,
    #[schema(value_type = String, format = DateTime)]
    pub created_at: Millis,
    #[schema(value_type = Option<String>, format = DateTime)]
    pub last_used_at: Option<Millis>,
    pub revoked: bool,
}

#[derive(FromRow)]
struct TokenRow {
    id: i64,
    name: String,
    created_at: Millis,
    last_used_at: Option<Millis>,
    revoked: bool,
}

/// How a request proved who it is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Credential {
    Cookie,
    Token { id: i64 },
}

impl Store {
    pub async fn user_count(&self) -> Result<i64, StoreError> {
        Ok(sqlx::query_scalar("SELECT COUNT(*) FROM users")
            .fetch_one(self.pool())
            .await?)
    }

    pub async fn create_user(
        &self,
        username: &str,
        display_name: &str,
        role: Role,
        password_hash: &str,
    ) -> Result<User, StoreError> {
        let id: i64 = sqlx::query_scalar(
            "INSERT INTO users (username, display_name, role, password_hash, created_at)
             VALUES (?, ?, ?, ?, ?) RETURNING id",
        )
        .bind(username)
        .bind(display_name)
        .bind(role.as_str())
        .bind(password_hash)
        .bind(Millis::now())
        .fetch_one(self.pool())
        .await
        .map_err(|e| StoreError::from(e).on_field("username"))?;
        self.user(id).await
    }

    pub async fn user(&self, id: i64) -> Result<User, StoreError> {
        let row: Option<UserRow> =
            sqlx::query_as(&format!("SELECT {USER_COLUMNS} FROM users WHERE id = ?"))
                .bind(id)
                .fetch_optional(self.pool())
                .await?;
        Ok(row
            .ok_or(StoreError::NotFound { what: "user" })?
            .into_user()?
            .0)
    }

    /// The user and their password hash, for a log-in.
    pub async fn user_by_name(&self, username: &str) -> Result<Option<(User, String)>, StoreError> {
        let row: Option<UserRow> = sqlx::query_as(&format!(
            "SELECT {USER_COLUMNS} FROM users WHERE username = ?"
        ))
        .bind(username)
        .fetch_optional(self.pool())
        .await?;
        row.map(UserRow::into_user).transpose()
    }

    pub async fn password_hash(&self, id: i64) -> Result<String, StoreError> {
        sqlx::query_scalar("SELECT password_hash FROM users WHERE id = ?")
            .bind(id)
            .fetch_optional(self.pool())
            .await?
            .ok_or(StoreError::NotFound { what: "user" })
    }

    pub async fn list_users(&self, page: PageQuery) -> Result<Page<User>, StoreError> {
        let (limit, offset) = page.bounds();
        let rows: Vec<UserRow> = sqlx::query_as(&format!(
            "SELECT {USER_COLUMNS} FROM users ORDER BY id LIMIT ? OFFSET ?"
        ))
        .bind(limit)
        .bind(offset)
        .fetch_all(self.pool())
        .await?;
        let items = rows
            .into_iter()
            .map(|r| r.into_user().map(|(u, _)| u))
            .collect::<Result<_, _>>()?;
        Ok(Page {
            items,
            total: self.user_count().await?,
            limit,
            offset,
        })
    }

    pub async fn update_user(
        &self,
        id: i64,
        display_name: Option<&str>,
        role: Option<Role>,
        disabled: Option<bool>,
        password_hash: Option<&str>,
    ) -> Result<User, StoreError> {
        let done = sqlx::query(
            "UPDATE users SET display_name = COALESCE(?, display_name),
                 role = COALESCE(?, role), disabled = COALESCE(?, disabled),
                 password_hash = COALESCE(?, password_hash)
             WHERE id = ?",
        )
        .bind(display_name)
        .bind(role.map(|r| r.as_str()))
        .bind(disabled)
        .bind(password_hash)
        .bind(id)
        .execute(self.pool())
        .await?;
        if done.rows_affected() == 0 {
            return Err(StoreError::NotFound { what: "user" });
        }
        if disabled == Some(true) || password_hash.is_some() {
            // A disabled user or a changed password ends every browser log-in.
            sqlx::query("DELETE FROM auth_sessions WHERE user_id = ?")
                .bind(id)
                .execute(self.pool())
                .await?;
        }
        self.user(id).await
    }

    pub async fn count_active_admins(&self) -> Result<i64, StoreError> {
        Ok(
            sqlx::query_scalar("SELECT COUNT(*) FROM users WHERE role = 'admin' AND disabled = 0")
                .fetch_one(self.pool())
                .await?,
        )
    }

    pub async fn create_auth_session(
        &self,
        user_id: i64,
        token_hash: &[u8],
        expires_at: Millis,
    ) -> Result<(), StoreError> {
        sqlx::query(
            "INSERT INTO auth_sessions (token_hash, user_id, created_at, expires_at) VALUES (?, ?, ?, ?)",
        )
        .bind(token_hash)
        .bind(user_id)
        .bind(Millis::now())
        .bind(expires_at)
        .execute(self.pool())
        .await?;
        Ok(())
    }

    pub async fn delete_auth_session(&self, token_hash: &[u8]) -> Result<(), StoreError> {
        sqlx::query("DELETE FROM auth_sessions WHERE token_hash = ?")
            .bind(token_hash)
            .execute(self.pool())
            .await?;
        Ok(())
    }

    /// The enabled user a cookie or a token belongs to, if it is valid now.
    pub async fn user_for_secret(
        &self,
        token_hash: &[u8],
        is_cookie: bool,
    ) -> Result<Option<(User, Credential)>, StoreError> {
        let now = Millis::now();
        let found: Option<(i64, Option<i64>)> = if is_cookie {
            sqlx::query_as(
                "SELECT user_id, NULL FROM auth_sessions WHERE token_hash = ? AND expires_at > ?",
            )
            .bind(token_hash)
            .bind(now)
            .fetch_optional(self.pool())
            .await?
        } else {
            sqlx::query_as(
                "SELECT user_id, id FROM api_tokens WHERE token_hash = ? AND revoked = 0",
            )
            .bind(token_hash)
            .fetch_optional(self.pool())
            .await?
        };
        let Some((user_id, token_id)) = found else {
            return Ok(None);
        };
        let user = self.user(user_id).await?;
        if user.disabled {
            return Ok(None);
        }
        let credential = match token_id {
            Some(id) => {
                sqlx::query("UPDATE api_tokens SET last_used_at = ? WHERE id = ?")
                    .bind(now)
                    .bind(id)
                    .execute(self.pool())
                    .await?;
                Credential::Token { id }
            }
            None => Credential::Cookie,
        };
        Ok(Some((user, credential)))
    }

    pub async fn create_api_token(
        &self,
        user_id: i64,
        name: &str,
        token_hash: &[u8],
    ) -> Result<ApiToken, StoreError> {
        let id: i64 = sqlx::query_scalar(
            "INSERT INTO api_tokens (user_id, name, token_hash, created_at) VALUES (?, ?, ?, ?) RETURNING id",
        )
        .bind(user_id)
        .bind(name)
        .bind(token_hash)
        .bind(Millis::now())
        .fetch_one(self.pool())
        .await?;
        self.api_token(user_id, id).await
    }

    pub async fn api_token(&self, user_id: i64, id: i64) -> Result<ApiToken, StoreError> {
        let row: Option<TokenRow> = sqlx::query_as(
            "SELECT id, name, created_at, last_used_at, revoked FROM api_tokens WHERE user_id = ? AND id = ?",
        )
        .bind(user_id)
        .bind(id)
        .fetch_optional(self.pool())
        .await?;
        row.map(token_from_row)
            .ok_or(StoreError::NotFound { what: "token" })
    }

    pub async fn list_api_tokens(&self, user_id: i64) -> Result<Vec<ApiToken>, StoreError> {
        let rows: Vec<TokenRow> = sqlx::query_as(
            "SELECT id, name, created_at, last_used_at, revoked FROM api_tokens WHERE user_id = ? ORDER BY id",
        )
        .bind(user_id)
        .fetch_all(self.pool())
        .await?;
        Ok(rows.into_iter().map(token_from_row).collect())
    }

    pub async fn revoke_api_token(&self, user_id: i64, id: i64) -> Result<ApiToken, StoreError> {
        let done = sqlx::query("UPDATE api_tokens SET revoked = 1 WHERE user_id = ? AND id = ?")
            .bind(user_id)
            .bind(id)
            .execute(self.pool())
            .await?;
        if done.rows_affected() == 0 {
            return Err(StoreError::NotFound { what: "token" });
        }
        self.api_token(user_id, id).await
    }
}

fn token_from_row(r: TokenRow) -> ApiToken {
    ApiToken {
        id: r.id,
        name: r.name,
        created_at: r.created_at,
        last_used_at: r.last_used_at,
        revoked: r.revoked,
    }
}
