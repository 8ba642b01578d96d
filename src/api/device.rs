//! The device: who holds it, its profile, and every command a therapist gives it. Only the
//! holder commands; any therapist or admin may press the emergency stop.

use std::sync::Arc;

use axum::extract::State;
use axum::http::StatusCode;
use axum::Json;
use serde::{Deserialize, Serialize};
use tokio::sync::{Mutex, RwLock};
use utoipa::ToSchema;

use super::auth::Auth;
use super::error::{ApiError, ApiResult, ErrorBody};
use super::extract::ApiJson;
use super::programmes::{check_gains, check_pattern};
use super::validate::referenced;
use super::AppState;
use crate::control::bws::BwsControllerKind;
use crate::control::limb3::Limb3ControllerConfig;
use crate::control::trajectory::{Limb3Trajectory, PassivePattern};
use crate::engine::core::{BwsOptions, EngineCommand, EngineConfig, EngineEvent, RunOptions};
use crate::engine::host::{EngineHost, HostError};
use crate::engine::mode::{DeviceKind, JointMask, Mode, Request};
use crate::engine::runtime::EngineStatus;
use crate::store::patients::Patient;
use crate::store::profiles::{profile_device, DeviceProfileRecord};
use crate::store::programmes::{BwsSupport, ProgrammeSettings};
use crate::store::recorder::{RecorderInput, SessionStart};
use crate::store::sessions::{NewSession, SessionMode};
use crate::store::users::Role;
use crate::store::{channels, Millis};

/// The engine and who holds it.
pub struct DeviceSlot {
    host: RwLock<Option<Arc<EngineHost>>>,
    control: Mutex<Control>,
}

#[derive(Clone, Debug, Default)]
struct Control {
    profile_id: Option<i64>,
    profile_name: String,
    holder: Option<Holder>,
}

#[derive(Clone, Debug, Serialize, ToSchema)]
pub struct Holder {
    pub user_id: i64,
    pub username: String,
    #[schema(value_type = String, format = DateTime)]
    pub since: Millis,
}

impl DeviceSlot {
    pub fn new(host: EngineHost, profile_id: i64, profile_name: String) -> Self {
        Self {
            host: RwLock::new(Some(Arc::new(host))),
            control: Mutex::new(Control {
                profile_id: Some(profile_id),
                profile_name,
                holder: None,
            }),
        }
    }

    pub async fn active_profile(&self) -> Option<i64> {
        self.control.lock().await.profile_id
    }

    pub async fn host(&self) -> ApiResult<Arc<EngineHost>> {
        self.host.read().await.clone().ok_or_else(|| {
            ApiError::new(
                StatusCode::SERVICE_UNAVAILABLE,
                "no_device",
                "no device is running: choose a device profile",
            )
        })
    }

    /// Stops the engine (at server shutdown).
    pub async fn shut_down(&self) {
        if let Some(host) = self.host.write().await.take() {
            let _ = tokio::task::spawn_blocking(move || drop(host)).await;
        }
    }
}

/// Changes of the device that every live client hears of.
#[derive(Clone, Debug, Serialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum DeviceNotice {
    ClaimChanged {
        holder: Option<Holder>,
    },
    ProfileChanged {
        profile_id: i64,
        device: DeviceKind,
    },
    SessionStarted {
        session_id: i64,
        mode: SessionMode,
        patient_id: i64,
        user: String,
    },
}

/// A command sent over the live socket, with the same checks as its REST route; returns
/// the mode after it.
pub async fn socket_command(state: &AppState, auth: &Auth, command: &str) -> ApiResult<Mode> {
    let request = match command {
        "heartbeat" => {
            let host = require_holder(state, auth).await?;
            host.send(EngineCommand::Heartbeat)?;
            return Ok(host.mode());
        }
        "estop" => {
            auth.require(Role::Therapist)?;
            let host = state.device.host().await?;
            let mode = host.request(Request::EStop).await?;
            state
                .audit_user(&auth.user, "device.estop", Some("device"), None, None)
                .await;
            return Ok(mode);
        }
        "stop" => Request::Stop,
        "pause" => Request::Pause,
        "resume" => Request::Resume,
        other => {
            return Err(ApiError::invalid(
                "command",
                format!("{other:?}: use heartbeat, stop, estop, pause or resume"),
            ))
        }
    };
    let host = require_holder(state, auth).await?;
    let mode = host.request(request).await?;
    state
        .audit_user(
            &auth.user,
            &format!("device.{command}"),
            Some("device"),
            None,
            None,
        )
        .await;
    Ok(mode)
}

#[derive(Serialize, ToSchema)]
pub struct DeviceStatus {
    pub device: DeviceKind,
    /// BWS unit: `"torque"` (the law's torque, simulated) or `"speed"` (a servo drive in speed
    /// mode, which makes the torque itself: the torque channels stay zero).
    pub bws_drive: crate::device::BwsDrive,
    pub profile_id: Option<i64>,
    pub profile_name: String,
    /// `{"mode": "idle" | "calibrate" | "training" | "run" | "bws" | "paused" |
    /// "protective_stop", ...}`.
    #[schema(value_type = Object)]
    pub mode: Mode,
    pub holder: Option<Holder>,
    /// The session recording now, if any.
    pub session_id: Option<i64>,
    /// Tick count, loop timing (jitter, misses) and dropped frames.
    #[schema(value_type = Object)]
    pub engine: EngineStatus,
    /// In a protective stop: why, in plain words with the numbers that tripped it.
    pub stop_reason: Option<String>,
}

async fn status_of(state: &AppState) -> ApiResult<DeviceStatus> {
    let host = state.device.host().await?;
    let control = state.device.control.lock().await.clone();
    let session_id = state.store.open_session_id().await?;
    Ok(DeviceStatus {
        device: host.device(),
        bws_drive: host.bws_drive(),
        profile_id: control.profile_id,
        profile_name: control.profile_name,
        mode: host.mode(),
        holder: control.holder,
        session_id,
        engine: host.status(),
        stop_reason: match host.mode() {
            Mode::ProtectiveStop { cause, .. } => Some(cause.explain()),
            _ => None,
        },
    })
}

/// The caller must hold the device.
async fn require_holder(state: &AppState, auth: &Auth) -> ApiResult<Arc<EngineHost>> {
    auth.require(Role::Therapist)?;
    let control = state.device.control.lock().await;
    match &control.holder {
        Some(h) if h.user_id == auth.user.id => {}
        Some(h) => {
            return Err(ApiError::forbidden(format!(
                "{} holds the device; only the holder may command it",
                h.username
            )))
        }
        None => {
            return Err(ApiError::conflict(
                "claim the device first (POST /api/device/claim)",
            ))
        }
    }
    drop(control);
    state.device.host().await
}

#[utoipa::path(get, path = "/api/device", tag = "device",
    responses((status = 200, body = DeviceStatus), (status = 401, body = ErrorBody)))]
pub async fn status(State(state): State<AppState>, _auth: Auth) -> ApiResult<Json<DeviceStatus>> {
    Ok(Json(status_of(&state).await?))
}

/// Take the device: from now on only you command it.
#[utoipa::path(post, path = "/api/device/claim", tag = "device",
    responses((status = 200, body = DeviceStatus), (status = 401, body = ErrorBody),
              (status = 403, body = ErrorBody), (status = 409, body = ErrorBody)))]
pub async fn claim(State(state): State<AppState>, auth: Auth) -> ApiResult<Json<DeviceStatus>> {
    auth.require(Role::Therapist)?;
    {
        let mut control = state.device.control.lock().await;
        match &control.holder {
            Some(h) if h.user_id != auth.user.id => {
                return Err(ApiError::conflict(format!(
                    "{} holds the device",
                    h.username
                )))
            }
            Some(_) => {}
            None => {
                let holder = Holder {
                    user_id: auth.user.id,
                    username: auth.user.username.clone(),
                    since: Millis::now(),
                };
                control.holder = Some(holder.clone());
                let _ = state.device_notices.send(DeviceNotice::ClaimChanged {
                    holder: Some(holder),
                });
            }
        }
    }
    state
        .audit_user(&auth.user, "device.claim", Some("device"), None, None)
        .await;
    Ok(Json(status_of(&state).await?))
}

/// Let the device go (the holder, or an admin for anyone). Refused while a session runs.
#[utoipa::path(post, path = "/api/device/release", tag = "device",
    responses((status = 200, body = DeviceStatus), (status = 401, body = ErrorBody),
              (status = 403, body = ErrorBody), (status = 409, body = ErrorBody)))]
pub async fn release(State(state): State<AppState>, auth: Auth) -> ApiResult<Json<DeviceStatus>> {
    auth.require(Role::Therapist)?;
    let host = state.device.host().await?;
    {
        let mut control = state.device.control.lock().await;
        match &control.holder {
            Some(h) if h.user_id == auth.user.id || auth.user.role == Role::Admin => {}
            Some(h) => {
                return Err(ApiError::forbidden(format!(
                    "{} holds the device",
                    h.username
                )))
            }
            None => return Err(ApiError::conflict("nobody holds the device")),
        }
        if !matches!(host.mode(), Mode::Idle | Mode::ProtectiveStop { .. }) {
            return Err(ApiError::conflict("stop the device before releasing it"));
        }
        control.holder = None;
        let _ = state
            .device_notices
            .send(DeviceNotice::ClaimChanged { holder: None });
    }
    state
        .audit_user(&auth.user, "device.release", Some("device"), None, None)
        .await;
    Ok(Json(status_of(&state).await?))
}

#[derive(Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ProfileChoice {
    pub profile_id: i64,
}

/// Drive another device profile (the holder, with the device idle): restarts the engine.
#[utoipa::path(post, path = "/api/device/profile", tag = "device", request_body = ProfileChoice,
    responses((status = 200, body = DeviceStatus), (status = 401, body = ErrorBody),
              (status = 403, body = ErrorBody), (status = 409, body = ErrorBody),
              (status = 422, body = ErrorBody)))]
pub async fn choose_profile(
    State(state): State<AppState>,
    auth: Auth,
    ApiJson(req): ApiJson<ProfileChoice>,
) -> ApiResult<Json<DeviceStatus>> {
    let host = require_holder(&state, &auth).await?;
    if host.mode() != Mode::Idle {
        return Err(ApiError::conflict(
            "the device must be idle to change its profile",
        ));
    }
    let profile = referenced(
        state.store.profile(req.profile_id).await,
        "profile_id",
        "profile",
        req.profile_id,
    )?;
    drop(host);
    let previous = state.device.control.lock().await.profile_id;
    let mut slot = state.device.host.write().await;
    // The old device goes first: the new profile may name the same port.
    if let Some(old) = slot.take() {
        let _ = tokio::task::spawn_blocking(move || drop(old)).await;
    }
    let started = start_host(&profile, state.recorder.clone()).await;
    let mut control = state.device.control.lock().await;
    match started {
        Ok(host) => {
            *slot = Some(Arc::new(host));
            control.profile_id = Some(profile.id);
            control.profile_name = profile.name.clone();
            let _ = state.device_notices.send(DeviceNotice::ProfileChanged {
                profile_id: profile.id,
                device: profile_device(&profile.connection.0),
            });
        }
        Err(e) => {
            // Back to what ran before, so a wrong port does not leave the clinic without a
            // device (the holder keeps it).
            let restored = match previous {
                Some(id) => match state.store.profile(id).await {
                    Ok(p) => start_host(&p, state.recorder.clone())
                        .await
                        .ok()
                        .map(|h| (p, h)),
                    Err(_) => None,
                },
                None => None,
            };
            let still = match restored {
                Some((p, h)) => {
                    *slot = Some(Arc::new(h));
                    control.profile_id = Some(p.id);
                    control.profile_name = p.name.clone();
                    format!("; still on {}", p.name)
                }
                None => {
                    control.profile_id = None;
                    control.profile_name = String::new();
                    "; no device is running".to_owned()
                }
            };
            return Err(
                ApiError::conflict(format!("could not open {}: {e}{still}", profile.name))
                    .with_field("profile_id"),
            );
        }
    }
    drop(control);
    drop(slot);
    state
        .audit_user(
            &auth.user,
            "device.profile",
            Some("device_profile"),
            Some(profile.id),
            None,
        )
        .await;
    Ok(Json(status_of(&state).await?))
}

/// Opens a profile's device and starts its engine, off the async threads (opening a
/// serial port waits for the board).
pub async fn start_host(
    profile: &DeviceProfileRecord,
    recorder: tokio::sync::mpsc::Sender<RecorderInput>,
) -> Result<EngineHost, String> {
    let connection = profile.connection.0.clone();
    let mut config = profile.gains.0.applied_to(EngineConfig {
        zero_offsets_rad: profile.zero_offsets_rad.0,
        ..EngineConfig::default()
    });
    if let Some(silent) = connection.silent_after_ticks() {
        config.limits.stale_ticks = config.limits.stale_ticks.max(silent + 1);
    }
    tokio::task::spawn_blocking(move || {
        let device = connection.open().map_err(|e| e.to_string())?;
        EngineHost::start(device, config, recorder).map_err(|e| e.to_string())
    })
    .await
    .map_err(|e| e.to_string())?
}

async fn simple_request(
    state: &AppState,
    auth: &Auth,
    request: Request,
    action: &str,
) -> ApiResult<Json<DeviceStatus>> {
    let host = require_holder(state, auth).await?;
    host.request(request).await?;
    state
        .audit_user(&auth.user, action, Some("device"), None, None)
        .await;
    Ok(Json(status_of(state).await?))
}

/// Enter calibration: the joints hold, and may be jogged and zeroed.
#[utoipa::path(post, path = "/api/device/calibrate", tag = "device",
    responses((status = 200, body = DeviceStatus), (status = 401, body = ErrorBody),
              (status = 403, body = ErrorBody), (status = 409, body = ErrorBody)))]
pub async fn calibrate(State(s): State<AppState>, auth: Auth) -> ApiResult<Json<DeviceStatus>> {
    simple_request(&s, &auth, Request::Calibrate, "device.calibrate").await
}

#[utoipa::path(post, path = "/api/device/pause", tag = "device",
    responses((status = 200, body = DeviceStatus), (status = 401, body = ErrorBody),
              (status = 403, body = ErrorBody), (status = 409, body = ErrorBody)))]
pub async fn pause(State(s): State<AppState>, auth: Auth) -> ApiResult<Json<DeviceStatus>> {
    simple_request(&s, &auth, Request::Pause, "device.pause").await
}

#[utoipa::path(post, path = "/api/device/resume", tag = "device",
    responses((status = 200, body = DeviceStatus), (status = 401, body = ErrorBody),
              (status = 403, body = ErrorBody), (status = 409, body = ErrorBody)))]
pub async fn resume(State(s): State<AppState>, auth: Auth) -> ApiResult<Json<DeviceStatus>> {
    simple_request(&s, &auth, Request::Resume, "device.resume").await
}

/// End the current activity normally (the session closes).
#[utoipa::path(post, path = "/api/device/stop", tag = "device",
    responses((status = 200, body = DeviceStatus), (status = 401, body = ErrorBody),
              (status = 403, body = ErrorBody), (status = 409, body = ErrorBody)))]
pub async fn stop(State(s): State<AppState>, auth: Auth) -> ApiResult<Json<DeviceStatus>> {
    simple_request(&s, &auth, Request::Stop, "device.stop").await
}

/// Clear a protective stop (after the cause is dealt with).
#[utoipa::path(post, path = "/api/device/reset", tag = "device",
    responses((status = 200, body = DeviceStatus), (status = 401, body = ErrorBody),
              (status = 403, body = ErrorBody), (status = 409, body = ErrorBody)))]
pub async fn reset(State(s): State<AppState>, auth: Auth) -> ApiResult<Json<DeviceStatus>> {
    simple_request(&s, &auth, Request::ResetStop, "device.reset_stop").await
}

/// Emergency stop: any therapist or admin, holder or not. The drives go to their safe state
/// within a tick and stay there until a reset.
#[utoipa::path(post, path = "/api/device/estop", tag = "device",
    responses((status = 200, body = DeviceStatus), (status = 401, body = ErrorBody),
              (status = 403, body = ErrorBody)))]
pub async fn estop(State(state): State<AppState>, auth: Auth) -> ApiResult<Json<DeviceStatus>> {
    auth.require(Role::Therapist)?;
    let host = state.device.host().await?;
    host.request(Request::EStop).await?;
    state
        .audit_user(&auth.user, "device.estop", Some("device"), None, None)
        .await;
    Ok(Json(status_of(&state).await?))
}

/// The holder's client is alive; without one every 0.5 s a running session pauses.
#[utoipa::path(post, path = "/api/device/heartbeat", tag = "device",
    responses((status = 204), (status = 401, body = ErrorBody), (status = 403, body = ErrorBody),
              (status = 409, body = ErrorBody)))]
pub async fn heartbeat(State(state): State<AppState>, auth: Auth) -> ApiResult<StatusCode> {
    let host = require_holder(&state, &auth).await?;
    host.send(EngineCommand::Heartbeat)?;
    Ok(StatusCode::NO_CONTENT)
}

#[derive(Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Jog {
    /// 0 hip, 1 knee, 2 ankle.
    pub joint: usize,
    /// 0 stops; limited to 0.5 rad/s.
    pub speed_rad_per_s: f64,
}

/// Calibration: move one joint at a speed (0 stops it).
#[utoipa::path(post, path = "/api/device/jog", tag = "device", request_body = Jog,
    responses((status = 204), (status = 401, body = ErrorBody), (status = 403, body = ErrorBody),
              (status = 409, body = ErrorBody), (status = 422, body = ErrorBody)))]
pub async fn jog(
    State(state): State<AppState>,
    auth: Auth,
    ApiJson(req): ApiJson<Jog>,
) -> ApiResult<StatusCode> {
    let host = require_holder(&state, &auth).await?;
    if req.joint > 2 {
        return Err(ApiError::invalid("joint", "0 (hip), 1 (knee) or 2 (ankle)"));
    }
    let max = EngineConfig::default().jog_speed_max_rad_per_s;
    super::validate::within("speed_rad_per_s", req.speed_rad_per_s, -max, max)?;
    if host.mode() != Mode::Calibrate {
        return Err(ApiError::conflict("jogging needs calibration mode"));
    }
    host.send(EngineCommand::Jog {
        joint: req.joint,
        speed_rad_per_s: req.speed_rad_per_s,
    })?;
    Ok(StatusCode::NO_CONTENT)
}

#[derive(Serialize, ToSchema)]
pub struct ZeroResult {
    /// The encoder offsets now in use and saved to the device profile, rad.
    pub offsets_rad: [f64; 3],
}

/// Calibration: the current pose becomes every joint's zero; saved to the profile.
#[utoipa::path(post, path = "/api/device/zero", tag = "device",
    responses((status = 200, body = ZeroResult), (status = 401, body = ErrorBody),
              (status = 403, body = ErrorBody), (status = 409, body = ErrorBody)))]
pub async fn zero(State(state): State<AppState>, auth: Auth) -> ApiResult<Json<ZeroResult>> {
    let host = require_holder(&state, &auth).await?;
    if host.mode() != Mode::Calibrate {
        return Err(ApiError::conflict("setting zeros needs calibration mode"));
    }
    let mut events = host.subscribe_events();
    host.send(EngineCommand::SetZero)?;
    let wait = async {
        loop {
            match events.recv().await {
                Ok(EngineEvent::ZeroSet { offsets_rad, .. }) => return Ok(offsets_rad),
                Ok(EngineEvent::Refused { reason, .. }) => return Err(HostError::Refused(reason)),
                Ok(_) | Err(tokio::sync::broadcast::error::RecvError::Lagged(_)) => {}
                Err(_) => return Err(HostError::NoAnswer(std::time::Duration::ZERO)),
            }
        }
    };
    let offsets_rad = tokio::time::timeout(std::time::Duration::from_secs(2), wait)
        .await
        .map_err(|_| HostError::NoAnswer(std::time::Duration::from_secs(2)))??;
    if let Some(profile) = state.device.active_profile().await {
        state
            .store
            .set_profile_offsets(profile, offsets_rad)
            .await?;
    }
    state
        .audit_detail(
            &auth.user,
            "device.zero",
            Some("device"),
            None,
            None,
            format!("offsets {offsets_rad:?} rad"),
        )
        .await;
    Ok(Json(ZeroResult { offsets_rad }))
}

async fn patient_for(state: &AppState, id: i64) -> ApiResult<Patient> {
    referenced(state.store.patient(id).await, "patient_id", "patient", id)
}

async fn programme_settings(
    state: &AppState,
    id: Option<i64>,
    device: DeviceKind,
) -> ApiResult<Option<ProgrammeSettings>> {
    let Some(id) = id else { return Ok(None) };
    let programme = referenced(
        state.store.programme(id).await,
        "programme_id",
        "programme",
        id,
    )?;
    if programme.settings.0.device() != device {
        return Err(ApiError::invalid(
            "programme_id",
            format!("programme {id} is for the other device"),
        ));
    }
    Ok(Some(programme.settings.0))
}

fn joints_of(field: &str, joints: [bool; 3]) -> ApiResult<JointMask> {
    let mask = JointMask(joints);
    if mask.is_empty() {
        return Err(ApiError::invalid(field, "choose at least one joint"));
    }
    Ok(mask)
}

/// What a start needs besides its engine commands.
struct Start<'a> {
    mode: SessionMode,
    patient: &'a Patient,
    programme_id: Option<i64>,
    trajectory_id: Option<i64>,
    settings: serde_json::Value,
    reference_for_trajectory: Option<i64>,
    tracks_reference: bool,
    request: Request,
}

/// Prepares the engine, opens the session, and starts it; the recorder hears of the
/// session before the engine does, so it misses none of its samples.
async fn start_session(
    state: &AppState,
    auth: &Auth,
    host: &EngineHost,
    prepare: Vec<EngineCommand>,
    start: Start<'_>,
) -> ApiResult<(StatusCode, Json<SessionStarted>)> {
    if host.mode() != Mode::Idle
        && !(start.mode == SessionMode::Training && host.mode() == Mode::Calibrate)
    {
        return Err(ApiError::conflict(format!(
            "the device is busy ({}); stop it first",
            mode_name(&host.mode())
        )));
    }
    let device = host.device();
    host.send(EngineCommand::NarrowLimits(
        start.patient.limits.0.applied_to(&host.limits()),
    ))?;
    for command in prepare {
        host.send(command)?;
    }
    let session_id = state
        .store
        .create_session(NewSession {
            user_id: auth.user.id,
            patient_id: Some(start.patient.id),
            programme_id: start.programme_id,
            trajectory_id: start.trajectory_id,
            device,
            mode: start.mode,
            settings: &start.settings,
            tick_hz: host.tick_hz(),
            channels: channels::names(device),
        })
        .await?;
    let begin = RecorderInput::Begin(Box::new(SessionStart {
        session_id,
        mode: start.mode,
        device,
        patient_id: Some(start.patient.id),
        programme_id: start.programme_id,
        tick_hz: host.tick_hz(),
        reference_for_trajectory: start.reference_for_trajectory,
        tracks_reference: start.tracks_reference,
    }));
    state
        .recorder
        .send(begin)
        .await
        .map_err(|_| ApiError::internal("the recorder has stopped"))?;
    // The holder's client has just acted: count that as its heartbeat.
    host.send(EngineCommand::Heartbeat)?;
    if let Err(e) = host.request(start.request).await {
        let _ = state
            .recorder
            .send(RecorderInput::Discard { session_id })
            .await;
        return Err(e.into());
    }
    let _ = state.device_notices.send(DeviceNotice::SessionStarted {
        session_id,
        mode: start.mode,
        patient_id: start.patient.id,
        user: auth.user.username.clone(),
    });
    state
        .audit_detail(
            &auth.user,
            match start.mode {
                SessionMode::Training => "device.start_training",
                SessionMode::Run => "device.start_run",
                SessionMode::Bws => "device.start_bws",
            },
            Some("session"),
            Some(session_id),
            Some(start.patient.id),
            start.settings.to_string(),
        )
        .await;
    Ok((StatusCode::CREATED, Json(SessionStarted { session_id })))
}

fn mode_name(mode: &Mode) -> &'static str {
    match mode {
        Mode::Idle => "idle",
        Mode::Calibrate => "calibrating",
        Mode::Training { .. } => "training",
        Mode::Run { .. } => "running",
        Mode::Bws => "supporting",
        Mode::Paused { .. } => "paused",
        Mode::ProtectiveStop { .. } => "in a protective stop",
    }
}

#[derive(Serialize, ToSchema)]
pub struct SessionStarted {
    pub session_id: i64,
}

#[derive(Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct TrainingStart {
    pub patient_id: i64,
    pub programme_id: Option<i64>,
    /// Hip, knee, ankle (default: the programme's, or all).
    pub joints: Option<[bool; 3]>,
}

/// Start Training: the limb follows the therapist's hand and the motion is recorded; when
/// it stops, the motion becomes a trajectory of the patient.
#[utoipa::path(post, path = "/api/device/training", tag = "device", request_body = TrainingStart,
    responses((status = 201, body = SessionStarted), (status = 401, body = ErrorBody),
              (status = 403, body = ErrorBody), (status = 409, body = ErrorBody),
              (status = 422, body = ErrorBody)))]
pub async fn start_training(
    State(state): State<AppState>,
    auth: Auth,
    ApiJson(req): ApiJson<TrainingStart>,
) -> ApiResult<(StatusCode, Json<SessionStarted>)> {
    let host = require_holder(&state, &auth).await?;
    if host.device() != DeviceKind::Limb3 {
        return Err(ApiError::conflict("Training needs the limb robot"));
    }
    let patient = patient_for(&state, req.patient_id).await?;
    let programme = programme_settings(&state, req.programme_id, DeviceKind::Limb3).await?;
    let joints = req.joints.or(match programme {
        Some(ProgrammeSettings::Limb3 { joints, .. }) => Some(joints),
        _ => None,
    });
    let joints = joints_of("joints", joints.unwrap_or([true; 3]))?;
    let settings = serde_json::json!({ "joints": joints.0 });
    start_session(
        &state,
        &auth,
        &host,
        Vec::new(),
        Start {
            mode: SessionMode::Training,
            patient: &patient,
            programme_id: req.programme_id,
            trajectory_id: None,
            settings,
            reference_for_trajectory: None,
            tracks_reference: false,
            request: Request::StartTraining { joints },
        },
    )
    .await
}

#[derive(Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct RunStart {
    pub patient_id: i64,
    pub trajectory_id: i64,
    pub programme_id: Option<i64>,
    /// `{"kind": "pffc" | "pid" | "pd_gravity", ...gains}` (default: the programme's, or
    /// PFFC with the default gains).
    #[schema(value_type = Option<Object>)]
    pub controller: Option<Limb3ControllerConfig>,
    pub repetitions: Option<u32>,
    /// Trajectory time per real second, 0.1 to 2.
    pub speed: Option<f64>,
    pub joints: Option<[bool; 3]>,
    /// Record this run's torques as the trajectory's reference (default: when it has none
    /// yet, as the seed's first unloaded run).
    pub record_reference: Option<bool>,
}

/// Start a Run: the robot replays a trajectory with the chosen controller.
#[utoipa::path(post, path = "/api/device/run", tag = "device", request_body = RunStart,
    responses((status = 201, body = SessionStarted), (status = 401, body = ErrorBody),
              (status = 403, body = ErrorBody), (status = 409, body = ErrorBody),
              (status = 422, body = ErrorBody)))]
pub async fn start_run(
    State(state): State<AppState>,
    auth: Auth,
    ApiJson(req): ApiJson<RunStart>,
) -> ApiResult<(StatusCode, Json<SessionStarted>)> {
    let host = require_holder(&state, &auth).await?;
    if host.device() != DeviceKind::Limb3 {
        return Err(ApiError::conflict("a Run needs the limb robot"));
    }
    let patient = patient_for(&state, req.patient_id).await?;
    let programme = programme_settings(&state, req.programme_id, DeviceKind::Limb3).await?;
    let (p_joints, p_controller, p_reps, p_speed) = match programme {
        Some(ProgrammeSettings::Limb3 {
            joints,
            controller,
            repetitions,
            speed,
        }) => (
            Some(joints),
            Some(controller),
            Some(repetitions),
            Some(speed),
        ),
        _ => (None, None, None, None),
    };
    let options = RunOptions {
        controller: req
            .controller
            .or(p_controller)
            .unwrap_or(RunOptions::default().controller),
        repetitions: req.repetitions.or(p_reps).unwrap_or(1),
        speed: req.speed.or(p_speed).unwrap_or(1.0),
    };
    if !(1..=100).contains(&options.repetitions) {
        return Err(ApiError::invalid("repetitions", "from 1 to 100"));
    }
    super::validate::within("speed", options.speed, 0.1, 2.0)?;
    let gains =
        serde_json::to_value(options.controller).map_err(|e| ApiError::internal(e.to_string()))?;
    check_gains("controller", &gains)?;
    let joints = joints_of("joints", req.joints.or(p_joints).unwrap_or([true; 3]))?;
    let trajectory = referenced(
        state.store.trajectory(req.trajectory_id).await,
        "trajectory_id",
        "trajectory",
        req.trajectory_id,
    )?;
    if trajectory.summary.patient_id != patient.id {
        return Err(ApiError::invalid(
            "trajectory_id",
            "this trajectory belongs to another patient",
        ));
    }
    let replay = Limb3Trajectory::from_table(&trajectory.table())
        .map_err(|e| ApiError::invalid("trajectory_id", format!("unusable trajectory: {e}")))?;
    let reference = state.store.reference(trajectory.summary.id).await?;
    let record_reference = req.record_reference.unwrap_or(reference.is_none());
    let tracks_reference = reference.is_some() && !record_reference;
    let mut prepare = vec![
        EngineCommand::LoadTrajectory(Box::new(replay)),
        EngineCommand::SetRunOptions(options),
    ];
    prepare.push(match reference {
        // A run that records the reference runs without one, as the seed's first run.
        Some(r) if !record_reference => EngineCommand::LoadReference(Box::new(r)),
        _ => EngineCommand::ClearReference,
    });
    let settings = serde_json::json!({
        "controller": options.controller,
        "repetitions": options.repetitions,
        "speed": options.speed,
        "joints": joints.0,
        "record_reference": record_reference,
        "tracks_reference": tracks_reference,
    });
    start_session(
        &state,
        &auth,
        &host,
        prepare,
        Start {
            mode: SessionMode::Run,
            patient: &patient,
            programme_id: req.programme_id,
            trajectory_id: Some(trajectory.summary.id),
            settings,
            reference_for_trajectory: record_reference.then_some(trajectory.summary.id),
            tracks_reference,
            request: Request::StartRun { joints },
        },
    )
    .await
}

#[derive(Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct BwsStart {
    pub patient_id: i64,
    pub programme_id: Option<i64>,
    pub support: Option<BwsSupport>,
    /// `{"kind": "healthy_gait" | "patient_gait" | "hold" | "sinusoid", ...}`.
    #[schema(value_type = Option<Object>)]
    pub pattern: Option<PassivePattern>,
    #[schema(value_type = Option<String>)]
    pub controller: Option<BwsControllerKind>,
}

/// Start body-weight support.
#[utoipa::path(post, path = "/api/device/bws", tag = "device", request_body = BwsStart,
    responses((status = 201, body = SessionStarted), (status = 401, body = ErrorBody),
              (status = 403, body = ErrorBody), (status = 409, body = ErrorBody),
              (status = 422, body = ErrorBody)))]
pub async fn start_bws(
    State(state): State<AppState>,
    auth: Auth,
    ApiJson(req): ApiJson<BwsStart>,
) -> ApiResult<(StatusCode, Json<SessionStarted>)> {
    let host = require_holder(&state, &auth).await?;
    if host.device() != DeviceKind::Bws {
        return Err(ApiError::conflict("body-weight support needs the BWS unit"));
    }
    let patient = patient_for(&state, req.patient_id).await?;
    let programme = programme_settings(&state, req.programme_id, DeviceKind::Bws).await?;
    let (p_support, p_pattern, p_controller) = match programme {
        Some(ProgrammeSettings::Bws {
            support,
            pattern,
            controller,
        }) => (Some(support), Some(pattern), Some(controller)),
        _ => (None, None, None),
    };
    let support = req
        .support
        .or(p_support)
        .ok_or_else(|| ApiError::invalid("support", "say how much support to give"))?;
    let pattern = req
        .pattern
        .or(p_pattern)
        .unwrap_or(PassivePattern::HealthyGait);
    check_pattern("pattern", &pattern)?;
    let controller = req
        .controller
        .or(p_controller)
        .unwrap_or(BwsControllerKind::PdCompensated);
    let force_n = match support {
        BwsSupport::Newtons { force_n } => {
            super::validate::within("support.force_n", force_n, 0.0, 1000.0)?;
            force_n
        }
        BwsSupport::PercentBodyWeight { percent } => {
            super::validate::within("support.percent", percent, 0.0, 60.0)?;
            let mass = patient.body_mass_kg.ok_or_else(|| {
                ApiError::invalid("support.percent", "the patient has no body mass on record")
            })?;
            BwsOptions::percent_body_weight(percent, mass, pattern, controller).support_force_n
        }
    };
    if force_n > patient.limits.bws_support_force_max_n {
        return Err(ApiError::invalid(
            "support",
            format!(
                "{force_n:.0} N is above the patient's limit of {:.0} N",
                patient.limits.bws_support_force_max_n
            ),
        ));
    }
    let options = BwsOptions {
        support_force_n: force_n,
        pattern,
        controller,
    };
    let settings = serde_json::json!({
        "support_force_n": force_n,
        "pattern": pattern,
        "controller": controller,
    });
    start_session(
        &state,
        &auth,
        &host,
        vec![EngineCommand::SetBwsOptions(options)],
        Start {
            mode: SessionMode::Bws,
            patient: &patient,
            programme_id: req.programme_id,
            trajectory_id: None,
            settings,
            reference_for_trajectory: None,
            tracks_reference: false,
            request: Request::StartBws,
        },
    )
    .await
}
