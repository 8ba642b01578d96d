//! The HTTP API: axum routes under `/api`, authenticated by cookie or token, documented by
//! the OpenAPI document the routes themselves generate (utoipa).

pub mod audit;
pub mod auth;
pub mod console;
pub mod device;
pub mod error;
pub mod extract;
pub mod live;
pub mod openapi;
pub mod patients;
pub mod profiles;
pub mod programmes;
pub mod sessions;
pub mod trajectories;
pub mod users;
pub mod validate;

use std::ops::Deref;
use std::sync::Arc;

use governor::DefaultKeyedRateLimiter;
use tokio::sync::{broadcast, mpsc};

use crate::store::audit::AuditRecord;
use crate::store::recorder::{RecorderInput, RecorderNotice};
use crate::store::users::User;
use crate::store::Store;

pub use openapi::router;

/// What every handler can reach.
#[derive(Clone)]
pub struct AppState(Arc<Shared>);

pub struct Shared {
    pub store: Store,
    pub device: device::DeviceSlot,
    pub recorder: mpsc::Sender<RecorderInput>,
    pub notices: broadcast::Sender<RecorderNotice>,
    pub device_notices: broadcast::Sender<device::DeviceNotice>,
    pub live_rerun: live::LiveRerun,
    pub login_limiter: DefaultKeyedRateLimiter<String>,
    /// A real argon2 hash to verify against when the username does not exist.
    pub dummy_hash: String,
}

impl Deref for AppState {
    type Target = Shared;
    fn deref(&self) -> &Shared {
        &self.0
    }
}

impl AppState {
    pub fn new(shared: Shared) -> Self {
        Self(Arc::new(shared))
    }

    /// Appends to the audit log. A failure to audit is logged, not returned: the action
    /// it records has already happened.
    pub async fn audit_user(
        &self,
        user: &User,
        action: &str,
        target_kind: Option<&str>,
        target_id: Option<i64>,
        patient_id: Option<i64>,
    ) {
        self.audit_detail(
            user,
            action,
            target_kind,
            target_id,
            patient_id,
            String::new(),
        )
        .await
    }

    pub async fn audit_detail(
        &self,
        user: &User,
        action: &str,
        target_kind: Option<&str>,
        target_id: Option<i64>,
        patient_id: Option<i64>,
        detail: String,
    ) {
        let record = AuditRecord {
            user_id: Some(user.id),
            username: Some(&user.username),
            action,
            target_kind,
            target_id,
            patient_id,
            detail,
        };
        if let Err(e) = self.store.audit(record).await {
            tracing::error!("audit log: {e}");
        }
    }

    pub async fn audit_anonymous(&self, action: &str, username: &str) {
        let record = AuditRecord {
            action,
            detail: format!("username {username:?}"),
            ..Default::default()
        };
        if let Err(e) = self.store.audit(record).await {
            tracing::error!("audit log: {e}");
        }
    }
}
