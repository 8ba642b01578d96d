//! Recorded sessions: lists, metrics, samples over a time range (decimated to envelopes on
//! request), notes, and CSV export.

use axum::body::Body;
use axum::extract::State;
use axum::http::header;
use axum::response::{IntoResponse, Response};
use axum::Json;
use serde::Deserialize;
use utoipa::{IntoParams, ToSchema};

use super::auth::Auth;
use super::error::{ApiError, ApiResult, ErrorBody};
use super::extract::{ApiJson, ApiPath, ApiQuery};
use super::{validate, AppState};
use crate::store::samples::{SampleWindow, WindowQuery};
use crate::store::sessions::{Session, SessionFilter};
use crate::store::users::Role;
use crate::store::{Page, PageQuery};

/// Most values one undecimated response may carry.
const MAX_VALUES: usize = 2_000_000;
/// Most buckets a decimated response may ask for.
const MAX_POINTS: usize = 20_000;
/// Seconds of samples per CSV block.
const CSV_BLOCK_S: f64 = 10.0;

#[utoipa::path(get, path = "/api/sessions", tag = "sessions", params(SessionFilter, PageQuery),
    responses((status = 200, body = Page<Session>), (status = 400, body = ErrorBody),
              (status = 401, body = ErrorBody)))]
pub async fn list(
    State(state): State<AppState>,
    _auth: Auth,
    ApiQuery(filter): ApiQuery<SessionFilter>,
    ApiQuery(page): ApiQuery<PageQuery>,
) -> ApiResult<Json<Page<Session>>> {
    Ok(Json(state.store.list_sessions(&filter, page).await?))
}

#[utoipa::path(get, path = "/api/sessions/{id}", tag = "sessions", params(("id" = i64, Path)),
    responses((status = 200, body = Session), (status = 401, body = ErrorBody),
              (status = 404, body = ErrorBody)))]
pub async fn get(
    State(state): State<AppState>,
    _auth: Auth,
    ApiPath(id): ApiPath<i64>,
) -> ApiResult<Json<Session>> {
    Ok(Json(state.store.session(id).await?))
}

#[derive(Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct NotesChange {
    pub notes: String,
}

/// Set the therapist's notes.
#[utoipa::path(put, path = "/api/sessions/{id}/notes", tag = "sessions",
    params(("id" = i64, Path)), request_body = NotesChange,
    responses((status = 200, body = Session), (status = 401, body = ErrorBody),
              (status = 403, body = ErrorBody), (status = 404, body = ErrorBody),
              (status = 422, body = ErrorBody)))]
pub async fn set_notes(
    State(state): State<AppState>,
    auth: Auth,
    ApiPath(id): ApiPath<i64>,
    ApiJson(req): ApiJson<NotesChange>,
) -> ApiResult<Json<Session>> {
    auth.require(Role::Therapist)?;
    validate::text("notes", &req.notes, 20_000)?;
    let session = state.store.set_session_notes(id, &req.notes).await?;
    state
        .audit_user(
            &auth.user,
            "session.notes",
            Some("session"),
            Some(id),
            session.patient_id,
        )
        .await;
    Ok(Json(session))
}

#[derive(Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct SampleQuery {
    /// Window start, session seconds (default 0).
    pub from_s: Option<f64>,
    /// Window end, session seconds (default: the end).
    pub to_s: Option<f64>,
    /// Comma-separated channel names (default: all; see the session's `channels`).
    pub channels: Option<String>,
    /// Decimate to at most this many min/max buckets (1 to 20000).
    pub max_points: Option<usize>,
}

struct Resolved {
    channels: Vec<(usize, String)>,
    from_tick: u64,
    to_tick: u64,
}

fn resolve(session: &Session, q: &SampleQuery) -> ApiResult<Resolved> {
    let names = &session.channels.0;
    let channels: Vec<(usize, String)> = match &q.channels {
        None => names.iter().cloned().enumerate().collect(),
        Some(list) => list
            .split(',')
            .map(str::trim)
            .filter(|n| !n.is_empty())
            .map(|n| {
                names
                    .iter()
                    .position(|c| c == n)
                    .map(|i| (i, n.to_owned()))
                    .ok_or_else(|| {
                        ApiError::new(
                            axum::http::StatusCode::BAD_REQUEST,
                            "invalid_query",
                            format!("no channel {n:?} in this session"),
                        )
                        .with_field("channels")
                    })
            })
            .collect::<ApiResult<_>>()?,
    };
    if channels.is_empty() {
        return Err(bad_query("channels", "name at least one channel"));
    }
    let first = session.first_tick_u64();
    let to_tick_of = |s: f64| first + (s * session.tick_hz).ceil().max(0.0) as u64;
    let from_s = q.from_s.unwrap_or(0.0);
    if !from_s.is_finite() || from_s < 0.0 {
        return Err(bad_query("from_s", "a time of 0 s or later"));
    }
    let end = session.end_tick();
    let to_tick = match q.to_s {
        Some(t) if !t.is_finite() || t < from_s => {
            return Err(bad_query("to_s", "a time after from_s"))
        }
        Some(t) => to_tick_of(t).min(end),
        None => end,
    };
    if let Some(m) = q.max_points {
        if !(1..=MAX_POINTS).contains(&m) {
            return Err(bad_query("max_points", "from 1 to 20000"));
        }
    }
    Ok(Resolved {
        channels,
        from_tick: first + (from_s * session.tick_hz).floor() as u64,
        to_tick,
    })
}

fn bad_query(field: &str, message: &str) -> ApiError {
    ApiError::new(
        axum::http::StatusCode::BAD_REQUEST,
        "invalid_query",
        message,
    )
    .with_field(field)
}

/// Samples over a time range: every tick, or with `max_points` a min/max envelope per
/// bucket (peaks are never lost to decimation).
#[utoipa::path(get, path = "/api/sessions/{id}/samples", tag = "sessions",
    params(("id" = i64, Path), SampleQuery),
    responses((status = 200, body = SampleWindow), (status = 400, body = ErrorBody),
              (status = 401, body = ErrorBody), (status = 404, body = ErrorBody),
              (status = 422, body = ErrorBody)))]
pub async fn samples(
    State(state): State<AppState>,
    _auth: Auth,
    ApiPath(id): ApiPath<i64>,
    ApiQuery(q): ApiQuery<SampleQuery>,
) -> ApiResult<Json<SampleWindow>> {
    let session = state.store.session(id).await?;
    let r = resolve(&session, &q)?;
    let ticks = r.to_tick.saturating_sub(r.from_tick) as usize;
    if q.max_points.is_none() && ticks.saturating_mul(r.channels.len()) > MAX_VALUES {
        return Err(ApiError::invalid(
            "max_points",
            "this window holds too many samples: set max_points, fewer channels or a shorter range",
        ));
    }
    let window = state
        .store
        .sample_window(&WindowQuery {
            session_id: id,
            channels: &r.channels,
            first_tick: session.first_tick_u64(),
            tick_hz: session.tick_hz,
            from_tick: r.from_tick,
            to_tick: r.to_tick,
            max_points: q.max_points,
        })
        .await?;
    Ok(Json(window))
}

/// Every sample of every channel as CSV, streamed in blocks.
#[utoipa::path(get, path = "/api/sessions/{id}/samples.csv", tag = "sessions",
    params(("id" = i64, Path)),
    responses((status = 200, body = String, content_type = "text/csv"),
              (status = 401, body = ErrorBody), (status = 404, body = ErrorBody)))]
pub async fn export_csv(
    State(state): State<AppState>,
    auth: Auth,
    ApiPath(id): ApiPath<i64>,
) -> ApiResult<Response> {
    let session = state.store.session(id).await?;
    state
        .audit_user(
            &auth.user,
            "session.export_csv",
            Some("session"),
            Some(id),
            session.patient_id,
        )
        .await;
    let channels: Vec<(usize, String)> = session.channels.0.iter().cloned().enumerate().collect();
    let (tx, rx) = tokio::sync::mpsc::channel::<Result<Vec<u8>, std::io::Error>>(4);
    let store = state.store.clone();
    tokio::spawn(async move {
        let mut header = String::from("t_s");
        for (_, name) in &channels {
            header.push(',');
            header.push_str(name);
        }
        header.push('\n');
        if tx.send(Ok(header.into_bytes())).await.is_err() {
            return;
        }
        let first = session.first_tick_u64();
        let end = session.end_tick();
        let block = (CSV_BLOCK_S * session.tick_hz) as u64;
        let mut from = first;
        while from < end {
            let to = (from + block).min(end);
            let window = store
                .sample_window(&WindowQuery {
                    session_id: id,
                    channels: &channels,
                    first_tick: first,
                    tick_hz: session.tick_hz,
                    from_tick: from,
                    to_tick: to,
                    max_points: None,
                })
                .await;
            let chunk = match window {
                Ok(w) => Ok(window_csv(&w)),
                Err(e) => Err(std::io::Error::other(e.to_string())),
            };
            let failed = chunk.is_err();
            if tx.send(chunk).await.is_err() || failed {
                return;
            }
            from = to;
        }
    });
    let stream = tokio_stream::wrappers::ReceiverStream::new(rx);
    Ok((
        [
            (header::CONTENT_TYPE, "text/csv; charset=utf-8".to_owned()),
            (
                header::CONTENT_DISPOSITION,
                format!("attachment; filename=\"session-{id}.csv\""),
            ),
        ],
        Body::from_stream(stream),
    )
        .into_response())
}

fn window_csv(w: &SampleWindow) -> Vec<u8> {
    use std::fmt::Write;
    let mut out = String::with_capacity(w.t_s.len() * (w.series.len() + 1) * 10);
    for (i, t) in w.t_s.iter().enumerate() {
        let _ = write!(out, "{t}");
        for s in &w.series {
            let v = s
                .values
                .as_ref()
                .and_then(|v| v.get(i))
                .copied()
                .unwrap_or(f32::NAN);
            if v.is_nan() {
                out.push(',');
            } else {
                let _ = write!(out, ",{v}");
            }
        }
        out.push('\n');
    }
    out.into_bytes()
}

/// The session as a Rerun recording (`.rrd`): every stored channel on the `tick` and `time`
/// timelines, and the device's pose. Open it with `rerun session-N.rrd`.
#[utoipa::path(get, path = "/api/sessions/{id}/recording.rrd", tag = "sessions",
    params(("id" = i64, Path)),
    responses((status = 200, body = Vec<u8>, content_type = "application/octet-stream"),
              (status = 401, body = ErrorBody), (status = 404, body = ErrorBody)))]
pub async fn recording(
    State(state): State<AppState>,
    auth: Auth,
    ApiPath(id): ApiPath<i64>,
) -> ApiResult<Response> {
    let session = state.store.session(id).await?;
    let device = match session.device.as_str() {
        "bws" => crate::engine::mode::DeviceKind::Bws,
        _ => crate::engine::mode::DeviceKind::Limb3,
    };
    let channels: Vec<(usize, String)> = session.channels.0.iter().cloned().enumerate().collect();
    let first = session.first_tick_u64();
    let window = state
        .store
        .sample_window(&WindowQuery {
            session_id: id,
            channels: &channels,
            first_tick: first,
            tick_hz: session.tick_hz,
            from_tick: first,
            to_tick: session.end_tick(),
            max_points: None,
        })
        .await?;
    let started_unix_s = session.started_at.0 as f64 / 1000.0;
    let bytes = tokio::task::spawn_blocking(move || {
        crate::telemetry::rerun_log::session_recording(id, device, first, started_unix_s, &window)
    })
    .await
    .map_err(|e| ApiError::internal(e.to_string()))?
    .map_err(|e| ApiError::internal(e.to_string()))?;
    state
        .audit_user(
            &auth.user,
            "session.export_rrd",
            Some("session"),
            Some(id),
            session.patient_id,
        )
        .await;
    Ok((
        [
            (header::CONTENT_TYPE, "application/octet-stream".to_owned()),
            (
                header::CONTENT_DISPOSITION,
                format!("attachment; filename=\"session-{id}.rrd\""),
            ),
        ],
        bytes,
    )
        .into_response())
}
