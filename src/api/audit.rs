//! The audit log, read-only.

use axum::extract::State;
use axum::Json;

use super::auth::Auth;
use super::error::{ApiResult, ErrorBody};
use super::extract::ApiQuery;
use super::AppState;
use crate::store::audit::{AuditEntry, AuditFilter};
use crate::store::users::Role;
use crate::store::{Page, PageQuery};

/// Newest first (therapists and admins; reviewers see sessions, not who did what).
#[utoipa::path(get, path = "/api/audit", tag = "audit", params(AuditFilter, PageQuery),
    responses((status = 200, body = Page<AuditEntry>), (status = 401, body = ErrorBody),
              (status = 403, body = ErrorBody)))]
pub async fn list(
    State(state): State<AppState>,
    auth: Auth,
    ApiQuery(filter): ApiQuery<AuditFilter>,
    ApiQuery(page): ApiQuery<PageQuery>,
) -> ApiResult<Json<Page<AuditEntry>>> {
    auth.require(Role::Therapist)?;
    Ok(Json(state.store.list_audit(&filter, page).await?))
}
