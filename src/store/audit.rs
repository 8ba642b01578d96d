//! The append-only audit log: who did what to which patient or device, when. The table's
//! triggers refuse edits and deletions, so not even this code can rewrite history.

use serde::{Deserialize, Serialize};
use sqlx::FromRow;
use utoipa::{IntoParams, ToSchema};

use super::{Millis, Page, PageQuery, Store, StoreError};

#[derive(Clone, Debug, Serialize, ToSchema, FromRow)]
pub struct AuditEntry {
    pub id: i64,
    #[schema(value_type = String, format = DateTime)]
    pub at: Millis,
    pub user_id: Option<i64>,
    pub username: Option<String>,
    /// e.g. `patient.create`, `device.start_run`, `auth.login_failed`.
    pub action: String,
    pub target_kind: Option<String>,
    pub target_id: Option<i64>,
    pub patient_id: Option<i64>,
    pub detail: String,
}

/// An entry to append.
#[derive(Clone, Debug, Default)]
pub struct AuditRecord<'a> {
    pub user_id: Option<i64>,
    pub username: Option<&'a str>,
    pub action: &'a str,
    pub target_kind: Option<&'a str>,
    pub target_id: Option<i64>,
    pub patient_id: Option<i64>,
    pub detail: String,
}

#[derive(Clone, Debug, Default, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct AuditFilter {
    pub user_id: Option<i64>,
    pub patient_id: Option<i64>,
    /// Actions starting with this, e.g. `device.`.
    pub action: Option<String>,
}

impl Store {
    pub async fn audit(&self, r: AuditRecord<'_>) -> Result<(), StoreError> {
        sqlx::query(
            "INSERT INTO audit_log (at, user_id, username, action, target_kind, target_id,
                 patient_id, detail)
             VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
        )
        .bind(Millis::now())
        .bind(r.user_id)
        .bind(r.username)
        .bind(r.action)
        .bind(r.target_kind)
        .bind(r.target_id)
        .bind(r.patient_id)
        .bind(&r.detail)
        .execute(self.pool())
        .await?;
        Ok(())
    }

    pub async fn list_audit(
        &self,
        filter: &AuditFilter,
        page: PageQuery,
    ) -> Result<Page<AuditEntry>, StoreError> {
        let (limit, offset) = page.bounds();
        let prefix = filter.action.as_ref().map(|a| format!("{a}%"));
        let condition = "(?1 IS NULL OR user_id = ?1) AND (?2 IS NULL OR patient_id = ?2)
                         AND (?3 IS NULL OR action LIKE ?3)";
        let items = sqlx::query_as(&format!(
            "SELECT id, at, user_id, username, action, target_kind, target_id, patient_id, detail
             FROM audit_log WHERE {condition} ORDER BY id DESC LIMIT ?4 OFFSET ?5"
        ))
        .bind(filter.user_id)
        .bind(filter.patient_id)
        .bind(&prefix)
        .bind(limit)
        .bind(offset)
        .fetch_all(self.pool())
        .await?;
        let total =
            sqlx::query_scalar(&format!("SELECT COUNT(*) FROM audit_log WHERE {condition}"))
                .bind(filter.user_id)
                .bind(filter.patient_id)
                .bind(&prefix)
                .fetch_one(self.pool())
                .await?;
        Ok(Page {
            items,
            total,
            limit,
            offset,
        })
    }
}
