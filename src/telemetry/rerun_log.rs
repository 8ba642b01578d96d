//! Rerun: a session's stored samples as an `.rrd` recording, and a live logger that sends
//! the engine's samples to a viewer (or a file) from its own thread, batched, so Rerun never
//! slows the engine. Entity paths are the channel names (`/limb3/knee/q`,
//! `/bws/support_force`); timelines are `tick` (engine ticks), `time` (engine seconds) and
//! `wall_time` (the clock on the wall, for matching notes and video). The
//! limb's pose is drawn as its three links with joint points, the BWS unit as its rope and
//! chair.

use std::sync::mpsc as std_mpsc;
use std::time::Duration;

use nalgebra::Vector3;
use rerun::{RecordingStream, RecordingStreamBuilder, TimeColumn};

use crate::engine::core::EngineSample;
use crate::engine::host::LiveBatch;
use crate::engine::mode::DeviceKind;
use crate::model::limb3::{Limb3, Limb3Params};
use crate::store::channels;
use crate::store::samples::SampleWindow;

pub const APPLICATION_ID: &str = "rehab-console";
/// How long the live logger collects samples before sending them as columns.
const LIVE_BATCH: Duration = Duration::from_millis(100);
/// Poses drawn per second (the scalars keep every tick).
const POSE_HZ: f64 = 50.0;
/// The chair's travel is millimetres; drawn this many times larger to be seen.
const BWS_DRAWN_SCALE: f64 = 20.0;

#[derive(Debug, thiserror::Error)]
pub enum RerunError {
    #[error("rerun: {0}")]
    Stream(#[from] rerun::RecordingStreamError),
    #[error("rerun: {0}")]
    Serialize(#[from] rerun::SerializationError),
    #[error("rerun encoding: {0}")]
    Encode(String),
}

/// The viewer layouts, made by `tools/make_blueprints.py` (the Rust SDK has no blueprint
/// builder): per joint, set vs actual angle, torques and their parts, error; the cuff forces;
/// the pose. For the BWS unit: positions, angles, errors, support force, motor torque and
/// its PD and compensation parts, the Lyapunov function, the unit.
const LIMB3_BLUEPRINT: &[u8] = include_bytes!("../../assets/rerun/limb3.rbl");
const BWS_BLUEPRINT: &[u8] = include_bytes!("../../assets/rerun/bws.rbl");

/// Sends the device's layout and makes it the active one.
fn send_layout(rec: &RecordingStream, device: DeviceKind) -> Result<(), RerunError> {
    let bytes = match device {
        DeviceKind::Limb3 => LIMB3_BLUEPRINT,
        DeviceKind::Bws => BWS_BLUEPRINT,
    };
    let messages = re_log_encoding::decoder::decode_bytes(bytes)
        .map_err(|e| RerunError::Encode(format!("blueprint: {e}")))?;
    let Some(id) = messages.first().map(|m| m.store_id().clone()) else {
        return Ok(());
    };
    rec.send_blueprint(
        messages,
        re_log_types::BlueprintActivationCommand::make_active(id),
    );
    Ok(())
}

/// Where live logging goes.
#[derive(Clone, Debug)]
pub enum LiveTarget {
    /// A viewer's gRPC proxy, e.g. `rerun+http://127.0.0.1:9876/proxy`.
    Connect(String),
    /// An `.rrd` file of everything the server streams while it runs.
    Save(std::path::PathBuf),
}

fn entity(name: &str) -> String {
    format!("/{name}")
}

/// The stored samples of one session (every channel, every tick) as `.rrd` bytes.
pub fn session_recording(
    session_id: i64,
    device: DeviceKind,
    first_tick: u64,
    started_unix_s: f64,
    window: &SampleWindow,
) -> Result<Vec<u8>, RerunError> {
    let (rec, storage) = RecordingStreamBuilder::new(APPLICATION_ID)
        .recording_id(format!("rehab-session-{session_id}"))
        .memory()?;
    let ticks: Vec<i64> = window
        .t_s
        .iter()
        .map(|t| first_tick as i64 + (t * 1000.0).round() as i64)
        .collect();
    let indexes = || {
        [
            TimeColumn::new_sequence("tick", ticks.iter().copied()),
            TimeColumn::new_duration_secs("time", window.t_s.iter().copied()),
            TimeColumn::new_timestamp_secs_since_epoch(
                "wall_time",
                window.t_s.iter().map(|t| started_unix_s + t),
            ),
        ]
    };
    for series in &window.series {
        let Some(values) = &series.values else {
            continue;
        };
        rec.send_columns(
            entity(&series.name),
            indexes(),
            rerun::Scalars::update_fields()
                .with_scalars(values.iter().map(|v| f64::from(*v)))
                .columns_of_unit_batches()?,
        )?;
    }
    draw_session_poses(&rec, device, window, &ticks, started_unix_s)?;
    send_layout(&rec, device)?;
    rec.flush_blocking();
    storage
        .drain_as_bytes()
        .map_err(|e| RerunError::Encode(e.to_string()))
}

fn column<'a>(window: &'a SampleWindow, name: &str) -> Option<&'a [f32]> {
    window
        .series
        .iter()
        .find(|s| s.name == name)
        .and_then(|s| s.values.as_deref())
}

fn set_session_time(rec: &RecordingStream, tick: i64, t_s: f64, started_unix_s: f64) {
    rec.set_time_sequence("tick", tick);
    rec.set_duration_secs("time", t_s);
    rec.set_timestamp_secs_since_epoch("wall_time", started_unix_s + t_s);
}

fn draw_session_poses(
    rec: &RecordingStream,
    device: DeviceKind,
    window: &SampleWindow,
    ticks: &[i64],
    started_unix_s: f64,
) -> Result<(), RerunError> {
    let every = (1000.0 / POSE_HZ) as usize;
    match device {
        DeviceKind::Limb3 => {
            let (Some(hip), Some(knee), Some(ankle)) = (
                column(window, "limb3/hip/q"),
                column(window, "limb3/knee/q"),
                column(window, "limb3/ankle/q"),
            ) else {
                return Ok(());
            };
            let limb = Limb3::new(Limb3Params::default());
            for i in (0..window.t_s.len()).step_by(every) {
                set_session_time(rec, ticks[i], window.t_s[i], started_unix_s);
                let q = [f64::from(hip[i]), f64::from(knee[i]), f64::from(ankle[i])];
                log_limb_pose(rec, &limb, q)?;
            }
        }
        DeviceKind::Bws => {
            let Some(x) = column(window, "bws/x") else {
                return Ok(());
            };
            for i in (0..window.t_s.len()).step_by(every) {
                set_session_time(rec, ticks[i], window.t_s[i], started_unix_s);
                log_bws_pose(rec, f64::from(x[i]))?;
            }
        }
    }
    Ok(())
}

fn log_limb_pose(rec: &RecordingStream, limb: &Limb3, q: [f64; 3]) -> Result<(), RerunError> {
    let joints = limb.joint_positions(&Vector3::from(q));
    let points: Vec<[f32; 2]> = joints
        .iter()
        // Drawn hanging from the hip: y up in the viewer.
        .map(|p| [p.x as f32, p.y as f32])
        .collect();
    rec.log(
        "/limb3/pose/links",
        &rerun::LineStrips2D::new([points.clone()]),
    )?;
    rec.log(
        "/limb3/pose/joints",
        &rerun::Points2D::new(points).with_radii([0.015]),
    )?;
    Ok(())
}

fn log_bws_pose(rec: &RecordingStream, x_m: f64) -> Result<(), RerunError> {
    let chair = (-0.6 + BWS_DRAWN_SCALE * x_m) as f32;
    rec.log(
        "/bws/pose/rope",
        &rerun::LineStrips2D::new([[[0.0f32, 0.0], [0.0, chair]]]),
    )?;
    rec.log(
        "/bws/pose/chair",
        &rerun::Boxes2D::from_centers_and_sizes([(0.0, chair - 0.05)], [(0.3, 0.1)]),
    )?;
    Ok(())
}

/// The live logger: its own thread, fed by a bounded queue that the server fills without
/// waiting (a full queue drops the batch; Rerun is for watching, the recorder keeps the
/// record).
pub struct LiveLogger {
    input: std_mpsc::SyncSender<LiveBatch>,
}

impl LiveLogger {
    pub fn start(target: &LiveTarget, device: DeviceKind) -> Result<Self, RerunError> {
        let builder = RecordingStreamBuilder::new(APPLICATION_ID);
        let rec = match target {
            LiveTarget::Connect(url) => builder.connect_grpc_opts(url.clone(), None)?,
            LiveTarget::Save(path) => builder.save(path)?,
        };
        send_layout(&rec, device)?;
        let (input, batches) = std_mpsc::sync_channel::<LiveBatch>(256);
        std::thread::Builder::new()
            .name("rehab-rerun".into())
            .spawn(move || live_loop(rec, device, batches))
            .map_err(|e| RerunError::Encode(e.to_string()))?;
        Ok(Self { input })
    }

    /// Hands a batch over without waiting.
    pub fn offer(&self, batch: LiveBatch) -> bool {
        self.input.try_send(batch).is_ok()
    }
}

/// Collects samples for `LIVE_BATCH` at a time and sends each channel as one column.
fn live_loop(rec: RecordingStream, device: DeviceKind, batches: std_mpsc::Receiver<LiveBatch>) {
    let chans = channels::of_device(device);
    let limb = Limb3::new(Limb3Params::default());
    let mut pending: Vec<EngineSample> = Vec::new();
    // Wall-clock time of each pending sample: its batch's drain time, less a tick per
    // sample that came after it in the batch.
    let mut wall: Vec<f64> = Vec::new();
    let mut last_pose_tick = 0u64;
    let tick_hz = 1000.0;
    let mut open = true;
    while open {
        // Every chunk carries its own schema: fewer, longer chunks keep the stream small.
        let deadline = std::time::Instant::now() + LIVE_BATCH;
        loop {
            let left = deadline.saturating_duration_since(std::time::Instant::now());
            match batches.recv_timeout(left) {
                Ok(batch) => {
                    let drained = batch
                        .drained_at
                        .duration_since(std::time::UNIX_EPOCH)
                        .map(|d| d.as_secs_f64())
                        .unwrap_or(0.0);
                    let n = batch.samples.len();
                    wall.extend((0..n).map(|i| drained - (n - 1 - i) as f64 / tick_hz));
                    pending.extend(batch.samples.iter().copied());
                }
                Err(std_mpsc::RecvTimeoutError::Timeout) => break,
                Err(std_mpsc::RecvTimeoutError::Disconnected) => {
                    open = false;
                    break;
                }
            }
        }
        if pending.is_empty() {
            continue;
        }
        let ticks: Vec<i64> = pending.iter().map(|s| s.tick as i64).collect();
        let times: Vec<f64> = pending.iter().map(|s| s.tick as f64 / tick_hz).collect();
        for c in chans {
            let values = pending.iter().map(|s| (c.value)(s));
            let columns = match rerun::Scalars::update_fields()
                .with_scalars(values)
                .columns_of_unit_batches()
            {
                Ok(c) => c,
                Err(e) => {
                    tracing::warn!("rerun: {e}");
                    continue;
                }
            };
            let indexes = [
                TimeColumn::new_sequence("tick", ticks.iter().copied()),
                TimeColumn::new_duration_secs("time", times.iter().copied()),
                TimeColumn::new_timestamp_secs_since_epoch("wall_time", wall.iter().copied()),
            ];
            if let Err(e) = rec.send_columns(entity(c.name), indexes, columns) {
                tracing::warn!("rerun: {e}");
            }
        }
        for (s, wall_s) in pending.iter().zip(&wall) {
            if s.tick < last_pose_tick + (tick_hz / POSE_HZ) as u64 {
                continue;
            }
            last_pose_tick = s.tick;
            rec.set_time_sequence("tick", s.tick as i64);
            rec.set_duration_secs("time", s.tick as f64 / tick_hz);
            rec.set_timestamp_secs_since_epoch("wall_time", *wall_s);
            let drawn = match device {
                DeviceKind::Limb3 => log_limb_pose(&rec, &limb, s.limb.q),
                DeviceKind::Bws => log_bws_pose(&rec, s.bws.x),
            };
            if let Err(e) = drawn {
                tracing::warn!("{e}");
            }
        }
        pending.clear();
        wall.clear();
    }
    rec.flush_blocking();
}
