//! The recorder: files the engine's samples of the running session in batched
//! transactions, off the engine thread. It commits every half second, so a crash loses at
//! most that much, and it closes a session when the samples show its activity has ended.

use std::sync::Arc;
use std::time::Duration;

use tokio::sync::{broadcast, mpsc};

use super::channels;
use super::samples::{Chunk, ChunkBuilder};
use super::sessions::{BwsMetrics, Outcome, SessionEnd, SessionMetrics, SessionMode};
use super::trajectories::NewTrajectory;
use super::{Store, StoreError};
use crate::control::metrics::{ErrorAccumulator, Limb3Metrics, PeakTracker};
use crate::engine::core::{EngineEvent, EngineSample, ModeTag};
use crate::engine::mode::DeviceKind;
use crate::engine::recording::{ReferenceBuilder, TrainedTrajectoryBuilder};

/// How often the open chunk is committed.
pub const COMMIT_EVERY: Duration = Duration::from_millis(500);

/// Training ticks kept per trajectory point (50 Hz at 1 kHz).
const TRAJECTORY_KEEP_EVERY: usize = 20;

/// What the recorder reads, in the order it happened.
#[derive(Debug)]
pub enum RecorderInput {
    Samples(Arc<[EngineSample]>),
    Event(EngineEvent),
    /// Sent before the command that starts the session, so every sample of it follows.
    Begin(Box<SessionStart>),
    /// The engine refused to start the session: forget it.
    Discard {
        session_id: i64,
    },
}

#[derive(Clone, Debug)]
pub struct SessionStart {
    pub session_id: i64,
    pub mode: SessionMode,
    pub device: DeviceKind,
    pub patient_id: Option<i64>,
    pub programme_id: Option<i64>,
    pub tick_hz: f64,
    /// A Run whose first replay becomes this trajectory's reference torque.
    pub reference_for_trajectory: Option<i64>,
    /// A reference was loaded, so `tau_h - tau_R` is a torque error worth reporting.
    pub tracks_reference: bool,
}

/// What the recorder tells the rest of the server.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum RecorderNotice {
    SessionEnded {
        session_id: i64,
        outcome: Outcome,
        /// The trajectory a Training session produced.
        trajectory_id: Option<i64>,
    },
    /// Writing failed; the session's samples from here on are lost.
    WriteFailed { session_id: i64, error: String },
}

struct Active {
    start: SessionStart,
    builder: ChunkBuilder,
    pending: Vec<Chunk>,
    first_tick: Option<u64>,
    dropped: u64,
    saw_activity: bool,
    run_finished: bool,
    stop_cause: Option<String>,
    metrics: MetricsBuilder,
    trajectory: TrainedTrajectoryBuilder,
    reference: ReferenceBuilder,
    failed: bool,
}

impl Active {
    fn new(start: SessionStart) -> Self {
        let channels = channels::of_device(start.device);
        Self {
            metrics: MetricsBuilder::new(start.device, start.mode, start.tick_hz),
            start,
            builder: ChunkBuilder::new(channels),
            pending: Vec::new(),
            first_tick: None,
            dropped: 0,
            saw_activity: false,
            run_finished: false,
            stop_cause: None,
            trajectory: TrainedTrajectoryBuilder::new(TRAJECTORY_KEEP_EVERY),
            reference: ReferenceBuilder::default(),
            failed: false,
        }
    }

    /// Takes one sample; true when it ends the session.
    fn push(&mut self, s: &EngineSample) -> bool {
        let active = matches!(
            s.mode,
            ModeTag::Training | ModeTag::Approach | ModeTag::Run | ModeTag::Bws | ModeTag::Paused
        );
        if !self.saw_activity && !active {
            // Ticks from before the start command took effect.
            return false;
        }
        self.saw_activity = true;
        if self.first_tick.is_none() {
            self.first_tick = Some(s.tick);
        } else {
            self.dropped += s.dropped_before;
        }
        self.pending.extend(self.builder.push(s));
        self.metrics.push(s, self.start.tracks_reference);
        match self.start.mode {
            SessionMode::Training => self.trajectory.push(s),
            SessionMode::Run if self.start.reference_for_trajectory.is_some() => {
                self.reference.push(s)
            }
            _ => {}
        }
        // The first tick after the activity is kept: it shows how it ended.
        !active
    }

    fn outcome(&self) -> Outcome {
        if self.stop_cause.is_some() {
            Outcome::ProtectiveStop
        } else if self.start.mode == SessionMode::Run && !self.run_finished {
            Outcome::Stopped
        } else {
            Outcome::Completed
        }
    }
}

/// Summary metrics, accumulated tick by tick.
struct MetricsBuilder {
    device: DeviceKind,
    mode: SessionMode,
    dt: f64,
    error: ErrorAccumulator<3>,
    force: PeakTracker<1>,
    torque: PeakTracker<3>,
    torque_error: PeakTracker<3>,
    bws_passive: ErrorAccumulator<1>,
    bws_active: ErrorAccumulator<1>,
    support_sum: f64,
    support_peak: PeakTracker<1>,
}

impl MetricsBuilder {
    fn new(device: DeviceKind, mode: SessionMode, tick_hz: f64) -> Self {
        Self {
            device,
            mode,
            dt: 1.0 / tick_hz,
            error: ErrorAccumulator::default(),
            force: PeakTracker::default(),
            torque: PeakTracker::default(),
            torque_error: PeakTracker::default(),
            bws_passive: ErrorAccumulator::default(),
            bws_active: ErrorAccumulator::default(),
            support_sum: 0.0,
            support_peak: PeakTracker::default(),
        }
    }

    fn push(&mut self, s: &EngineSample, tracks_reference: bool) {
        let counted = match self.mode {
            SessionMode::Training => ModeTag::Training,
            SessionMode::Run => ModeTag::Run,
            SessionMode::Bws => ModeTag::Bws,
        };
        if s.mode != counted {
            return;
        }
        match self.device {
            DeviceKind::Limb3 => {
                self.error.add(s.limb.e, self.dt);
                let peak_cuff = s
                    .cuff_force_n
                    .iter()
                    .map(|f| f[0].hypot(f[1]))
                    .fold(0.0, f64::max);
                self.force.add([peak_cuff]);
                self.torque.add(s.limb.tau);
                if tracks_reference {
                    self.torque_error
                        .add(std::array::from_fn(|j| s.limb.tau_h[j] - s.limb.tau_ref[j]));
                }
            }
            DeviceKind::Bws => {
                self.bws_passive.add([s.bws.e_p], self.dt);
                self.bws_active.add([s.bws.e_a], self.dt);
                self.support_sum += s.bws.support_force;
                self.support_peak.add([s.bws.support_force]);
            }
        }
    }

    fn finish(&self, tracks_reference: bool) -> Option<SessionMetrics> {
        match self.device {
            DeviceKind::Limb3 if self.error.samples() > 0 => {
                Some(SessionMetrics::Limb3(Limb3Metrics {
                    duration_s: self.error.duration_s(),
                    ise_rad2_s: self.error.ise(),
                    rms_error_rad: self.error.rms(),
                    peak_error_rad: self.error.peak(),
                    peak_interaction_force_n: self.force.peak()[0],
                    peak_torque_error_nm: tracks_reference.then(|| self.torque_error.peak()),
                    peak_torque_nm: self.torque.peak(),
                }))
            }
            DeviceKind::Bws if self.bws_passive.samples() > 0 => {
                Some(SessionMetrics::Bws(BwsMetrics {
                    duration_s: self.bws_passive.duration_s(),
                    passive_ise_m2_s: self.bws_passive.ise()[0],
                    passive_rms_error_m: self.bws_passive.rms()[0],
                    passive_peak_error_m: self.bws_passive.peak()[0],
                    active_rms_error_rad: self.bws_active.rms()[0],
                    mean_support_force_n: self.support_sum / self.bws_passive.samples() as f64,
                    peak_support_force_n: self.support_peak.peak()[0],
                }))
            }
            _ => None,
        }
    }
}

pub struct Recorder {
    store: Store,
    active: Option<Active>,
    notices: broadcast::Sender<RecorderNotice>,
}

impl Recorder {
    pub fn new(store: Store, notices: broadcast::Sender<RecorderNotice>) -> Self {
        Self {
            store,
            active: None,
            notices,
        }
    }

    /// Runs until every sender of `input` is gone, then closes what is open.
    pub async fn run(mut self, mut input: mpsc::Receiver<RecorderInput>) {
        let mut commit = tokio::time::interval(COMMIT_EVERY);
        commit.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        loop {
            tokio::select! {
                message = input.recv() => match message {
                    Some(m) => self.handle(m).await,
                    None => break,
                },
                _ = commit.tick() => self.commit(true).await,
            }
        }
        if self.active.is_some() {
            self.finish().await;
        }
    }

    async fn handle(&mut self, message: RecorderInput) {
        match message {
            RecorderInput::Begin(start) => {
                if self.active.is_some() {
                    self.finish().await;
                }
                self.active = Some(Active::new(*start));
            }
            RecorderInput::Discard { session_id } => {
                if self
                    .active
                    .as_ref()
                    .is_some_and(|a| a.start.session_id == session_id)
                {
                    self.active = None;
                }
                if let Err(e) = self.store.discard_session(session_id).await {
                    tracing::warn!(session_id, "could not discard a session: {e}");
                }
            }
            RecorderInput::Event(event) => {
                let Some(active) = self.active.as_mut() else {
                    return;
                };
                match event {
                    EngineEvent::ProtectiveStop { cause, .. } => {
                        active.stop_cause = Some(format!(
                            "{}: {}",
                            cause.describe(),
                            serde_json::to_string(&cause).unwrap_or_default()
                        ));
                    }
                    EngineEvent::RunFinished { .. } => active.run_finished = true,
                    _ => {}
                }
            }
            RecorderInput::Samples(batch) => {
                let mut ended = false;
                if let Some(active) = self.active.as_mut() {
                    for s in batch.iter() {
                        if active.push(s) {
                            ended = true;
                            break;
                        }
                    }
                }
                if ended {
                    self.finish().await;
                }
            }
        }
    }

    /// Writes what has been collected; with `open_chunk`, the chunk still filling too.
    async fn commit(&mut self, open_chunk: bool) {
        let Some(active) = self.active.as_mut() else {
            return;
        };
        if open_chunk {
            active.pending.extend(active.builder.take());
        }
        if active.pending.is_empty() || active.failed {
            active.pending.clear();
            return;
        }
        let chunks = std::mem::take(&mut active.pending);
        let first_tick = active.first_tick.unwrap_or(0);
        let dropped = std::mem::take(&mut active.dropped);
        if let Err(e) = self
            .store
            .append_samples(active.start.session_id, first_tick, &chunks, dropped)
            .await
        {
            active.failed = true;
            tracing::error!(
                session_id = active.start.session_id,
                "recording failed: {e}"
            );
            let _ = self.notices.send(RecorderNotice::WriteFailed {
                session_id: active.start.session_id,
                error: e.to_string(),
            });
        }
    }

    async fn finish(&mut self) {
        self.commit(true).await;
        let Some(active) = self.active.take() else {
            return;
        };
        let session_id = active.start.session_id;
        let outcome = active.outcome();
        let end = SessionEnd {
            outcome,
            stop_cause: active.stop_cause.clone(),
            metrics: active.metrics.finish(active.start.tracks_reference),
        };
        // What the session produced is stored before its outcome, which readers take as
        // the sign that the session is complete.
        let result: Result<Option<i64>, StoreError> = async {
            let mut trajectory_id = None;
            if let (Some(patient_id), Some(table)) =
                (active.start.patient_id, active.trajectory.finish())
            {
                let name = format!("Training of session {session_id}");
                trajectory_id = Some(
                    self.store
                        .create_trajectory(NewTrajectory {
                            patient_id,
                            programme_id: active.start.programme_id,
                            name: &name,
                            source_session_id: Some(session_id),
                            table: &table,
                        })
                        .await?,
                );
            }
            if let (Some(trajectory), Some(reference)) = (
                active.start.reference_for_trajectory,
                active.reference.finish(),
            ) {
                // Only an unloaded replay that ran through makes a reference.
                if outcome == Outcome::Completed {
                    self.store
                        .save_reference(trajectory, session_id, &reference)
                        .await?;
                }
            }
            self.store.end_session(session_id, &end).await?;
            Ok(trajectory_id)
        }
        .await;
        match result {
            Ok(trajectory_id) => {
                let _ = self.notices.send(RecorderNotice::SessionEnded {
                    session_id,
                    outcome,
                    trajectory_id,
                });
            }
            Err(e) => {
                tracing::error!(session_id, "could not close the session: {e}");
                let _ = self.notices.send(RecorderNotice::WriteFailed {
                    session_id,
                    error: e.to_string(),
                });
            }
        }
    }
}
