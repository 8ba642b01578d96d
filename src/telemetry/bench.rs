//! `rehab-console bench ws`: the server (this binary, `serve`, simulated limb) twice for
//! the same time, once with no live clients and once with N clients on loopback each
//! subscribed at 60 frames/s; reports the pump-to-client latency of every frame, frames
//! and ticks lost, and the engine's loop timing of both runs side by side.

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use futures_util::{SinkExt, StreamExt};
use serde::Serialize;
use serde_json::{json, Value};
use tokio_tungstenite::tungstenite::client::IntoClientRequest;
use tokio_tungstenite::tungstenite::Message;

use crate::engine::timing::TimingSummary;

const PASSWORD: &str = "bench-admin-password";
const CHANNELS: [&str; 12] = [
    "limb3/hip/q_set",
    "limb3/hip/q",
    "limb3/hip/tau",
    "limb3/hip/cuff_force",
    "limb3/knee/q_set",
    "limb3/knee/q",
    "limb3/knee/tau",
    "limb3/knee/cuff_force",
    "limb3/ankle/q_set",
    "limb3/ankle/q",
    "limb3/ankle/tau",
    "limb3/ankle/cuff_force",
];

#[derive(Debug, thiserror::Error)]
pub enum WsBenchError {
    #[error("{0}")]
    Setup(String),
}

fn setup<E: std::fmt::Display>(e: E) -> WsBenchError {
    WsBenchError::Setup(e.to_string())
}

#[derive(Debug, Serialize)]
pub struct WsBench {
    pub clients: usize,
    pub seconds: f64,
    pub frames: u64,
    pub dropped_frames: u64,
    pub lost_ticks: u64,
    /// Pump-to-client latency of every frame's newest tick, over all clients; the tick
    /// itself is at most one pump period (2 ms) older.
    pub latency_p50_ms: f64,
    pub latency_p99_ms: f64,
    pub latency_max_ms: f64,
    pub engine_without_clients: TimingSummary,
    pub engine_with_clients: TimingSummary,
}

struct Served {
    child: Child,
    base: String,
    _dir: TempDir,
}

impl Drop for Served {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// A folder under the system's temporary folder, removed on drop.
struct TempDir(std::path::PathBuf);

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn serve(tag: &str) -> Result<Served, WsBenchError> {
    use std::io::BufRead;
    let dir =
        TempDir(std::env::temp_dir().join(format!("rehab-bench-ws-{}-{tag}", std::process::id())));
    let mut child = Command::new(std::env::current_exe().map_err(setup)?)
        .args(["serve", "--bind", "127.0.0.1:0", "--data-dir"])
        .arg(&dir.0)
        .env("REHAB_ADMIN_PASSWORD", PASSWORD)
        .env("RUST_LOG", "error")
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .map_err(setup)?;
    let stdout = child.stdout.take().ok_or_else(|| setup("no stdout"))?;
    let mut lines = std::io::BufReader::new(stdout).lines();
    let base = loop {
        match lines.next() {
            Some(Ok(line)) => {
                if let Some(rest) = line.split("listening on ").nth(1) {
                    break rest.trim().to_owned();
                }
            }
            _ => return Err(setup("the server exited before listening")),
        }
    };
    std::thread::spawn(move || for _ in lines {});
    Ok(Served {
        child,
        base,
        _dir: dir,
    })
}

async fn token(base: &str) -> Result<String, WsBenchError> {
    let http = reqwest::Client::builder()
        .cookie_store(true)
        .build()
        .map_err(setup)?;
    http.post(format!("{base}/api/auth/login"))
        .json(&json!({"username": "admin", "password": PASSWORD}))
        .send()
        .await
        .map_err(setup)?
        .error_for_status()
        .map_err(setup)?;
    let created: Value = http
        .post(format!("{base}/api/auth/tokens"))
        .json(&json!({"name": "bench"}))
        .send()
        .await
        .map_err(setup)?
        .json()
        .await
        .map_err(setup)?;
    created["secret"]
        .as_str()
        .map(str::to_owned)
        .ok_or_else(|| setup("no token"))
}

async fn engine_timing(base: &str, token: &str) -> Result<TimingSummary, WsBenchError> {
    let status: Value = reqwest::Client::new()
        .get(format!("{base}/api/device"))
        .bearer_auth(token)
        .send()
        .await
        .map_err(setup)?
        .json()
        .await
        .map_err(setup)?;
    serde_json::from_value(status["engine"]["timing"].clone()).map_err(setup)
}

#[derive(Default)]
struct ClientTally {
    frames: u64,
    dropped_frames: u64,
    lost_ticks: u64,
    latencies_us: Vec<u64>,
}

async fn client(base: String, token: String, until: Instant) -> Result<ClientTally, WsBenchError> {
    let mut request = (base.replace("http://", "ws://") + "/api/ws")
        .into_client_request()
        .map_err(setup)?;
    request.headers_mut().insert(
        "authorization",
        format!("Bearer {token}").parse().map_err(setup)?,
    );
    let (mut socket, _) = tokio_tungstenite::connect_async(request)
        .await
        .map_err(setup)?;
    let subscribe = json!({"type": "subscribe", "channels": CHANNELS, "rate_hz": 60});
    socket
        .send(Message::Text(subscribe.to_string().into()))
        .await
        .map_err(setup)?;
    let mut tally = ClientTally::default();
    while Instant::now() < until {
        let Ok(Some(Ok(message))) =
            tokio::time::timeout(Duration::from_secs(2), socket.next()).await
        else {
            break;
        };
        let Message::Text(text) = message else {
            continue;
        };
        let received_us = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map(|d| d.as_micros() as i64)
            .unwrap_or(0);
        let v: Value = serde_json::from_str(&text).map_err(setup)?;
        if v["type"] != "frame" {
            continue;
        }
        tally.frames += 1;
        tally.dropped_frames += v["dropped_frames"].as_u64().unwrap_or(0);
        tally.lost_ticks += v["lost_ticks"].as_u64().unwrap_or(0);
        if let Some(drained) = v["drained_at_us"].as_i64() {
            tally
                .latencies_us
                .push((received_us - drained).max(0) as u64);
        }
    }
    Ok(tally)
}

pub async fn run(clients: usize, seconds: f64) -> Result<WsBench, WsBenchError> {
    let duration = Duration::from_secs_f64(seconds);
    let quiet = serve("quiet")?;
    let quiet_token = token(&quiet.base).await?;
    tokio::time::sleep(duration).await;
    let engine_without_clients = engine_timing(&quiet.base, &quiet_token).await?;
    drop(quiet);

    let busy = serve("busy")?;
    let busy_token = token(&busy.base).await?;
    let until = Instant::now() + duration;
    let tasks: Vec<_> = (0..clients)
        .map(|_| tokio::spawn(client(busy.base.clone(), busy_token.clone(), until)))
        .collect();
    let mut all = ClientTally::default();
    for t in tasks {
        let tally = t.await.map_err(setup)??;
        all.frames += tally.frames;
        all.dropped_frames += tally.dropped_frames;
        all.lost_ticks += tally.lost_ticks;
        all.latencies_us.extend(tally.latencies_us);
    }
    let engine_with_clients = engine_timing(&busy.base, &busy_token).await?;
    all.latencies_us.sort_unstable();
    let pct = |p: f64| {
        let n = all.latencies_us.len();
        if n == 0 {
            return f64::NAN;
        }
        all.latencies_us[((n as f64 * p) as usize).min(n - 1)] as f64 / 1000.0
    };
    Ok(WsBench {
        clients,
        seconds,
        frames: all.frames,
        dropped_frames: all.dropped_frames,
        lost_ticks: all.lost_ticks,
        latency_p50_ms: pct(0.5),
        latency_p99_ms: pct(0.99),
        latency_max_ms: pct(1.0),
        engine_without_clients,
        engine_with_clients,
    })
}
