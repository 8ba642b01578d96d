//! Live Rerun logging, switched on at start (`serve --rerun-connect`, `--rerun-save`) or
//! from the API (an admin points it at a viewer, or turns it off).

use axum::extract::State;
use axum::Json;
use serde::{Deserialize, Serialize};
use tokio::sync::{broadcast, Mutex};
use utoipa::ToSchema;

use super::auth::Auth;
use super::error::{ApiError, ApiResult, ErrorBody};
use super::extract::ApiJson;
use super::AppState;
use crate::store::users::Role;
use crate::telemetry::rerun_log::{LiveLogger, LiveTarget};

/// The running feed, if any.
#[derive(Default)]
pub struct LiveRerun {
    running: Mutex<Option<(LiveTarget, tokio::task::JoinHandle<()>)>>,
}

impl LiveRerun {
    /// Starts feeding `target`, replacing any feed already running.
    pub async fn start(&self, state: AppState, target: LiveTarget) {
        let mut running = self.running.lock().await;
        if let Some((_, task)) = running.take() {
            task.abort();
        }
        let task = tokio::spawn(feed_rerun(state, target.clone()));
        *running = Some((target, task));
    }

    pub async fn stop(&self) {
        if let Some((_, task)) = self.running.lock().await.take() {
            task.abort();
        }
    }

    pub async fn target(&self) -> Option<LiveTarget> {
        self.running.lock().await.as_ref().map(|(t, _)| t.clone())
    }
}

/// Feeds the live Rerun logger from whichever engine runs (a profile switch starts a new
/// engine, and a new logger for its device).
pub async fn feed_rerun(state: AppState, target: LiveTarget) {
    loop {
        let Ok(host) = state.device.host().await else {
            return;
        };
        let logger = match LiveLogger::start(&target, host.device()) {
            Ok(l) => l,
            Err(e) => {
                tracing::error!("live Rerun logging is off: {e}");
                return;
            }
        };
        let mut samples = host.subscribe_samples();
        drop(host);
        loop {
            match samples.recv().await {
                Ok(batch) => {
                    // A full queue drops the batch: the viewer is for watching.
                    let _ = logger.offer(batch);
                }
                Err(broadcast::error::RecvError::Lagged(_)) => {}
                Err(broadcast::error::RecvError::Closed) => break,
            }
        }
        if matches!(target, LiveTarget::Save(_)) {
            // One file holds one engine's run.
            return;
        }
    }
}

#[derive(Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct RerunSettings {
    /// A viewer's gRPC proxy (`rerun+http://HOST:9876/proxy`), or null for off.
    pub connect: Option<String>,
}

/// Where live data goes to Rerun now.
#[utoipa::path(get, path = "/api/live/rerun", tag = "live",
    responses((status = 200, body = RerunSettings), (status = 401, body = ErrorBody)))]
pub async fn get_rerun(State(state): State<AppState>, _auth: Auth) -> Json<RerunSettings> {
    Json(RerunSettings {
        connect: match state.live_rerun.target().await {
            Some(LiveTarget::Connect(url)) => Some(url),
            Some(LiveTarget::Save(path)) => Some(format!("file://{}", path.display())),
            None => None,
        },
    })
}

/// Point live logging at a Rerun viewer, or turn it off (admin).
#[utoipa::path(put, path = "/api/live/rerun", tag = "live", request_body = RerunSettings,
    responses((status = 200, body = RerunSettings), (status = 401, body = ErrorBody),
              (status = 403, body = ErrorBody), (status = 422, body = ErrorBody)))]
pub async fn set_rerun(
    State(state): State<AppState>,
    auth: Auth,
    ApiJson(req): ApiJson<RerunSettings>,
) -> ApiResult<Json<RerunSettings>> {
    auth.require(Role::Admin)?;
    match &req.connect {
        Some(url) => {
            let is_proxy = url
                .parse::<re_uri::RedapUri>()
                .is_ok_and(|u| matches!(u, re_uri::RedapUri::Proxy(_)));
            if !is_proxy {
                return Err(ApiError::invalid(
                    "connect",
                    "a viewer's proxy address, e.g. rerun+http://127.0.0.1:9876/proxy",
                ));
            }
            state
                .live_rerun
                .start(state.clone(), LiveTarget::Connect(url.clone()))
                .await;
        }
        None => state.live_rerun.stop().await,
    }
    state
        .audit_detail(
            &auth.user,
            "live.rerun",
            None,
            None,
            None,
            format!("{:?}", req.connect),
        )
        .await;
    Ok(Json(req))
}
