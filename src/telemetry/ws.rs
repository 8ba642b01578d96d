//! `/api/ws`: live frames and events for one client. Each client has its own broadcast
//! receiver and a bounded outgoing queue: a slow client loses frames (and is told how many
//! ticks), a client stuck for `STUCK_AFTER` is disconnected, and nobody else (least of all
//! the engine) waits for it.

use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use axum::extract::ws::{CloseFrame, Message, Utf8Bytes, WebSocket, WebSocketUpgrade};
use axum::extract::State;
use axum::response::Response;
use futures_util::{SinkExt, StreamExt};
use serde::Deserialize;
use serde_json::json;
use tokio::sync::{broadcast, mpsc};

use super::frame::FrameBuilder;
use crate::api::auth::Auth;
use crate::api::device::{socket_command, DeviceNotice};
use crate::api::error::ApiError;
use crate::api::AppState;
use crate::store::channels::{self, Channel};

/// Messages waiting for one client's socket (beyond what the kernel buffers).
const OUT_QUEUE: usize = 16;
/// A client that takes no message for this long is disconnected.
const STUCK_AFTER: Duration = Duration::from_secs(5);
const STATUS_EVERY: Duration = Duration::from_secs(1);
const MAX_RATE_HZ: f64 = 240.0;

#[derive(Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
enum ClientMessage {
    Subscribe {
        /// Channel names (default: every channel of the device).
        channels: Option<Vec<String>>,
        /// Frames per second, 1 to 240 (default 60).
        rate_hz: Option<f64>,
        /// Decimate frames with more ticks than this to min/max envelopes.
        max_points: Option<usize>,
        /// `json` (default) or `binary`.
        encoding: Option<String>,
    },
    Unsubscribe,
    /// `heartbeat`, `stop`, `estop`, `pause` or `resume`, with the REST API's role checks.
    Command {
        command: String,
    },
}

/// Opens the live socket (cookie or Bearer, like every route).
#[utoipa::path(get, path = "/api/ws", tag = "live",
    responses((status = 101, description = "Switching to the WebSocket protocol; see the README for its messages"),
              (status = 401, body = crate::api::error::ErrorBody)))]
pub async fn ws(State(state): State<AppState>, auth: Auth, upgrade: WebSocketUpgrade) -> Response {
    upgrade
        .max_message_size(64 * 1024)
        .on_upgrade(move |socket| client(state, auth, socket))
}

struct Subscription {
    builder: FrameBuilder,
    binary: bool,
}

fn unix_us(t: SystemTime) -> i64 {
    t.duration_since(UNIX_EPOCH)
        .map(|d| d.as_micros() as i64)
        .unwrap_or(0)
}

fn text(value: serde_json::Value) -> Message {
    Message::Text(Utf8Bytes::from(value.to_string()))
}

fn error_message(e: &ApiError) -> Message {
    text(json!({"type": "error", "code": e.code, "message": e.message, "field": e.field}))
}

async fn client(state: AppState, auth: Auth, socket: WebSocket) {
    let (mut sink, mut incoming) = socket.split();
    let (out, mut out_rx) = mpsc::channel::<Message>(OUT_QUEUE);
    // The writer: a send that does not complete within STUCK_AFTER ends the connection.
    let writer = tokio::spawn(async move {
        while let Some(message) = out_rx.recv().await {
            match tokio::time::timeout(STUCK_AFTER, sink.send(message)).await {
                Ok(Ok(())) => {}
                _ => return,
            }
        }
        let _ = sink
            .send(Message::Close(Some(CloseFrame {
                code: 1008,
                reason: Utf8Bytes::from_static("too slow: frames were not read"),
            })))
            .await;
    });

    let Ok(host) = state.device.host().await else {
        let _ = out.try_send(error_message(&ApiError::conflict("no device is running")));
        return;
    };
    let device = host.device();
    let tick_hz = host.tick_hz();
    let mut samples = host.subscribe_samples();
    let mut events = host.subscribe_events();
    let mut device_notices = state.device_notices.subscribe();
    let mut recorder_notices = state.notices.subscribe();
    let _ = out.try_send(text(json!({
        "type": "hello",
        "user": auth.user,
        "device": device,
        "channels": channels::names(device),
        "mode": host.mode(),
    })));

    let mut subscription: Option<Subscription> = None;
    let mut seq = 0u64;
    let mut dropped_frames = 0u64;
    let mut last_drained = SystemTime::UNIX_EPOCH;
    let mut stuck_since: Option<Instant> = None;
    let mut frame_timer = tokio::time::interval(Duration::from_millis(1000 / 60));
    frame_timer.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut status_timer = tokio::time::interval(STATUS_EVERY);

    loop {
        tokio::select! {
            message = incoming.next() => {
                let Some(Ok(message)) = message else { break };
                let reply = match message {
                    Message::Text(t) => handle(&state, &auth, device, tick_hz, t.as_str(), &mut subscription, &mut frame_timer).await,
                    Message::Close(_) => break,
                    _ => None,
                };
                if let Some(reply) = reply {
                    let _ = out.try_send(reply);
                }
            }
            batch = samples.recv() => match batch {
                Ok(batch) => {
                    last_drained = batch.drained_at;
                    if let Some(sub) = subscription.as_mut() {
                        batch.samples.iter().for_each(|s| sub.builder.push(s));
                    }
                }
                Err(broadcast::error::RecvError::Lagged(batches)) => {
                    if let Some(sub) = subscription.as_mut() {
                        // Each batch is one pump period of ticks.
                        let per_batch = (tick_hz * crate::engine::host::PUMP_PERIOD.as_secs_f64()).max(1.0);
                        sub.builder.lose((batches as f64 * per_batch) as u64);
                    }
                }
                Err(broadcast::error::RecvError::Closed) => break,
            },
            event = events.recv() => match event {
                Ok(e) => { let _ = out.try_send(text(json!({"type": "event", "event": e}))); }
                Err(broadcast::error::RecvError::Closed) => break,
                Err(_) => {}
            },
            notice = device_notices.recv() => {
                if let Ok(n) = notice {
                    let closes = matches!(n, DeviceNotice::ProfileChanged { .. });
                    let _ = out.try_send(text(json!({"type": "device", "notice": n})));
                    if closes {
                        // The old engine's streams end here; the client reconnects to the new one.
                        break;
                    }
                }
            },
            notice = recorder_notices.recv() => {
                if let Ok(n) = notice {
                    let _ = out.try_send(text(json!({"type": "session", "notice": n})));
                }
            },
            _ = frame_timer.tick() => {
                if out.is_closed() {
                    // The writer gave up on a stuck socket.
                    break;
                }
                let Some(sub) = subscription.as_mut() else { continue };
                if sub.builder.pending() == 0 {
                    continue;
                }
                if out.capacity() == 0 {
                    // The socket is not keeping up: this frame's ticks are lost to this client.
                    sub.builder.drop_pending();
                    dropped_frames += 1;
                    let since = *stuck_since.get_or_insert_with(Instant::now);
                    if since.elapsed() > STUCK_AFTER {
                        break;
                    }
                    continue;
                }
                stuck_since = None;
                seq += 1;
                if let Some(frame) = sub.builder.take(seq, std::mem::take(&mut dropped_frames), unix_us(last_drained)) {
                    let message = if sub.binary {
                        Message::Binary(frame.to_binary().into())
                    } else {
                        Message::Text(Utf8Bytes::from(frame.to_json()))
                    };
                    let _ = out.try_send(message);
                }
            }
            _ = status_timer.tick() => {
                if out.capacity() > 0 {
                    let _ = out.try_send(text(json!({
                        "type": "status", "mode": host.mode(), "engine": host.status(),
                    })));
                }
            }
        }
    }
    drop(out);
    let _ = writer.await;
}

async fn handle(
    state: &AppState,
    auth: &Auth,
    device: crate::engine::mode::DeviceKind,
    tick_hz: f64,
    raw: &str,
    subscription: &mut Option<Subscription>,
    frame_timer: &mut tokio::time::Interval,
) -> Option<Message> {
    let message: ClientMessage = match crate::api::extract::parse_json(raw.as_bytes()) {
        Ok(m) => m,
        Err(e) => return Some(error_message(&e)),
    };
    match message {
        ClientMessage::Subscribe {
            channels: wanted,
            rate_hz,
            max_points,
            encoding,
        } => {
            let all = channels::of_device(device);
            let chosen: Vec<&'static Channel> = match wanted {
                None => all.iter().collect(),
                Some(names) => {
                    let mut chosen = Vec::new();
                    for name in &names {
                        match all.iter().find(|c| c.name == name) {
                            Some(c) => chosen.push(c),
                            None => {
                                return Some(error_message(&ApiError::invalid(
                                    "channels",
                                    format!("no channel {name:?} on this device"),
                                )))
                            }
                        }
                    }
                    chosen
                }
            };
            let rate = rate_hz.unwrap_or(60.0);
            if !(1.0..=MAX_RATE_HZ).contains(&rate) {
                return Some(error_message(&ApiError::invalid(
                    "rate_hz",
                    "from 1 to 240 frames per second",
                )));
            }
            if max_points == Some(0) {
                return Some(error_message(&ApiError::invalid(
                    "max_points",
                    "at least 1",
                )));
            }
            let binary = match encoding.as_deref() {
                None | Some("json") => false,
                Some("binary") => true,
                Some(_) => {
                    return Some(error_message(&ApiError::invalid(
                        "encoding",
                        "json or binary",
                    )))
                }
            };
            let period = Duration::from_secs_f64(1.0 / rate);
            *frame_timer = tokio::time::interval(period);
            frame_timer.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
            let names: Vec<&str> = chosen.iter().map(|c| c.name).collect();
            let reply = json!({"type": "subscribed", "channels": names, "rate_hz": rate,
                               "max_points": max_points, "encoding": if binary { "binary" } else { "json" }});
            *subscription = Some(Subscription {
                builder: FrameBuilder::new(chosen, max_points, tick_hz),
                binary,
            });
            Some(text(reply))
        }
        ClientMessage::Unsubscribe => {
            *subscription = None;
            Some(text(json!({"type": "unsubscribed"})))
        }
        ClientMessage::Command { command } => match socket_command(state, auth, &command).await {
            Ok(mode) => {
                if command == "heartbeat" {
                    None
                } else {
                    Some(text(
                        json!({"type": "ack", "command": command, "mode": mode}),
                    ))
                }
            }
            Err(e) => Some(error_message(&e)),
        },
    }
}
