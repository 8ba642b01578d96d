//! One tick of the engine, without threads: read, compute for the current mode, blend across
//! mode changes, supervise, write, report. The runtime calls [`EngineCore::tick`] at the
//! loop rate; tests call it directly with any clock they like. Nothing in a tick allocates:
//! commands, samples and events are `Copy` or boxed on the async side, and displaced boxes
//! go back through the garbage queue to be freed there.

use rtrb::{Consumer, Producer};
use serde::{Deserialize, Serialize};

use super::mode::{transition, DeviceKind, JointMask, Mode, Refusal, Request, Resumable};
use super::supervisor::{SafetyLimits, StopCause, Supervisor};
use crate::control::bws::{BwsControlOutput, BwsController, BwsControllerKind, BwsGains};
use crate::control::limb3::{
    DriveLimits, Limb3ControlInput, Limb3Controller, Limb3ControllerConfig, PffcGains,
};
use crate::control::signals::{BwsSignals, Limb3Signals};
use crate::control::trajectory::{
    JointSetpoint, Limb3Trajectory, PassivePattern, PassiveSetpoint, RecordedPattern,
};
use crate::control::velocity::FilteredDerivative;
use crate::device::{Actuation, BwsDrive, Device, Reading};
use crate::model::bws::BwsParams;
use crate::model::limb3::{Limb3, Limb3Params, LinkPoint};
use crate::scenario::limb3::{ReferenceTorque, VELOCITY_CUTOFF_HZ};

/// Everything the engine needs besides its device.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct EngineConfig {
    pub tick_hz: f64,
    /// BWS law steps per tick (20 at 1 kHz gives the 20 kHz the seed's gains need).
    pub bws_substeps: u32,
    pub limits: SafetyLimits,
    /// The controller's nominal limb model.
    pub model: Limb3Params,
    pub cuffs: [LinkPoint; 3],
    pub drive_limits: DriveLimits,
    /// Joint hold and jog: gravity-compensated PD gains, damped to about half critical on
    /// the outstretched limb so a hold settles without ringing.
    pub hold_kp: [f64; 3],
    pub hold_kd: [f64; 3],
    /// Training admittance: set-point speed per unit of interaction torque, rad/(N m s).
    pub training_admittance: [f64; 3],
    /// Length of the torque blend across every mode change.
    pub ramp_s: f64,
    /// A Training, Run or BWS session pauses when the controlling client is silent this long.
    pub watchdog_s: f64,
    /// Speed of the smooth approach from the current pose to a trajectory's start.
    pub approach_speed_rad_per_s: f64,
    /// Encoder zero offsets from the device profile (the last calibration).
    pub zero_offsets_rad: [f64; 3],
    /// A replay's clock runs up to speed over this time.
    pub replay_ramp_s: f64,
    /// A BWS pattern fades in over this time (eq. 20 starts moving at 50 mm/s).
    pub bws_fade_in_s: f64,
    pub jog_speed_max_rad_per_s: f64,
    pub bws_gains: BwsGains,
    /// The same law's gains for a unit whose drive runs in speed mode (the hardware).
    pub bws_speed_gains: BwsGains,
    pub bws_model: BwsParams,
    /// Support-force ramp rate.
    pub bws_force_rate_n_per_s: f64,
}

impl Default for EngineConfig {
    fn default() -> Self {
        Self {
            tick_hz: 1000.0,
            bws_substeps: 20,
            limits: SafetyLimits::default(),
            model: Limb3Params::default(),
            cuffs: crate::device::sim::limb3::Limb3SimConfig::default().cuffs,
            drive_limits: DriveLimits::default(),
            hold_kp: [150.0, 60.0, 10.0],
            hold_kd: [6.0, 1.6, 0.13],
            training_admittance: [0.5, 0.8, 2.0],
            ramp_s: 0.2,
            watchdog_s: 0.5,
            approach_speed_rad_per_s: 0.3,
            zero_offsets_rad: [0.0; 3],
            replay_ramp_s: 0.5,
            bws_fade_in_s: 2.0,
            jog_speed_max_rad_per_s: 0.5,
            bws_gains: BwsGains::default(),
            bws_speed_gains: BwsGains::speed_mode(),
            bws_model: BwsParams::default(),
            bws_force_rate_n_per_s: 200.0,
        }
    }
}

/// How a Run replays its trajectory.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunOptions {
    pub controller: Limb3ControllerConfig,
    pub repetitions: u32,
    /// Trajectory time per real second (0.5 replays at half speed).
    pub speed: f64,
}

impl Default for RunOptions {
    fn default() -> Self {
        Self {
            controller: Limb3ControllerConfig::Pffc(PffcGains::default()),
            repetitions: 1,
            speed: 1.0,
        }
    }
}

/// What a BWS session does.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct BwsOptions {
    pub support_force_n: f64,
    pub pattern: PassivePattern,
    pub controller: BwsControllerKind,
}

impl BwsOptions {
    /// Support as a share of the patient's weight; the seed's 300 N is 44 % of 70 kg, and
    /// more than half is not used in practice.
    pub fn percent_body_weight(
        percent: f64,
        body_mass_kg: f64,
        pattern: PassivePattern,
        controller: BwsControllerKind,
    ) -> Self {
        Self {
            support_force_n: percent / 100.0 * body_mass_kg * crate::model::STANDARD_GRAVITY,
            pattern,
            controller,
        }
    }
}

impl Default for BwsOptions {
    fn default() -> Self {
        Self {
            support_force_n: 0.0,
            pattern: PassivePattern::Hold,
            controller: BwsControllerKind::PdCompensated,
        }
    }
}

/// Messages from the async side.
#[derive(Debug)]
pub enum EngineCommand {
    Request(Request),
    /// The controlling client is alive.
    Heartbeat,
    LoadTrajectory(Box<Limb3Trajectory>),
    LoadReference(Box<ReferenceTorque>),
    /// Runs from here on have no reference torque (`tau_R = 0`): a first, unloaded Run.
    ClearReference,
    /// The pattern `PassivePattern::Recorded` follows.
    LoadBwsPattern(Box<RecordedPattern>),
    SetRunOptions(RunOptions),
    SetBwsOptions(BwsOptions),
    /// Calibrate mode: move one joint's hold set-point at this speed (0 stops it).
    Jog {
        joint: usize,
        speed_rad_per_s: f64,
    },
    /// Calibrate mode: the current pose becomes every joint's zero.
    SetZero,
    /// The supervisor's limits for the next session: the device's own, narrowed by these
    /// (a patient's ranges and force limits). Accepted while idle or calibrating.
    NarrowLimits(SafetyLimits),
}

/// Heap objects the engine lets go of, sent back to be freed off the real-time thread.
#[derive(Debug)]
pub enum Garbage {
    Trajectory(Box<Limb3Trajectory>),
    Reference(Box<ReferenceTorque>),
    BwsPattern(Box<RecordedPattern>),
}

/// Things a therapist must see, as they happen.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
#[serde(rename_all = "snake_case", tag = "event")]
pub enum EngineEvent {
    ModeChanged {
        tick: u64,
        from: Mode,
        to: Mode,
    },
    Refused {
        tick: u64,
        reason: Refusal,
    },
    ProtectiveStop {
        tick: u64,
        cause: StopCause,
    },
    ZeroSet {
        tick: u64,
        offsets_rad: [f64; 3],
    },
    RunFinished {
        tick: u64,
        repetitions: u32,
    },
    /// A Run was asked for with no trajectory loaded.
    NoTrajectory {
        tick: u64,
    },
}

/// Mode of a sample, as a small number for compact storage.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ModeTag {
    #[default]
    Idle,
    Calibrate,
    Training,
    Approach,
    Run,
    Bws,
    Paused,
    ProtectiveStop,
}

/// One tick, everything a recorder or a live plot needs. Per-joint arrays are hip, knee,
/// ankle; BWS fields are zero on the limb and the reverse.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct EngineSample {
    pub tick: u64,
    pub t_s: f64,
    pub mode: ModeTag,
    /// Samples the queue could not take just before this one (a gap, never silent).
    pub dropped_before: u64,
    pub stop_latched: bool,
    /// Drives whose command hit their torque limit this tick.
    pub saturated: [bool; 3],
    /// The limb's signals (zero on the BWS unit).
    pub limb: Limb3Signals,
    pub qd: [f64; 3],
    /// Trajectory time while a Run replays (the reference torque is indexed by it).
    pub traj_t_s: Option<f64>,
    pub cuff_force_n: [[f64; 2]; 3],
    /// The BWS unit's signals (zero on the limb).
    pub bws: BwsSignals,
}

/// The async side's ends of the queues.
pub struct EngineQueues {
    pub commands: Producer<EngineCommand>,
    pub samples: Consumer<EngineSample>,
    pub events: Consumer<EngineEvent>,
    pub garbage: Consumer<Garbage>,
}

/// Queue sizes: samples hold 8 s at 1 kHz, so a recorder that stalls for seconds loses
/// nothing.
pub const SAMPLE_QUEUE: usize = 8192;
pub const COMMAND_QUEUE: usize = 64;
pub const EVENT_QUEUE: usize = 256;
pub const GARBAGE_QUEUE: usize = 16;
/// Commands taken per tick, so a flood cannot stretch one.
const COMMANDS_PER_TICK: usize = 16;
/// The longest gap between two frames of a speed-mode board that the law steps across; a
/// longer one (the board restarted, or the link was down far past its staleness limit) is
/// stepped as one tick.
const MAX_BOARD_STEP_S: f64 = 0.1;

/// Counters of what the engine could not hand over.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct DropCounters {
    pub samples: u64,
    pub events: u64,
    pub garbage: u64,
}

/// Where a Run is in its repetitions.
#[derive(Clone, Copy, Debug, PartialEq)]
enum RunPhase {
    Approach {
        from: [f64; 3],
        started_tick: u64,
        duration_s: f64,
    },
    Replay {
        started_tick: u64,
    },
}

pub struct EngineCore<D: Device> {
    device: D,
    config: EngineConfig,
    kind: DeviceKind,
    mode: Mode,
    tick: u64,
    dt: f64,
    supervisor: Supervisor,
    model: Limb3,
    hold: Limb3Controller,
    run: Limb3Controller,
    run_options: RunOptions,
    run_phase: RunPhase,
    /// Trajectory time of the replay (runs slower during the ramps and with `speed`).
    replay_t_s: f64,
    /// What this tick's sample reports of the replay: trajectory time and `tau_R`.
    replay_report: (Option<f64>, [f64; 3]),
    /// Tick at which the replay clock began to slow for the trajectory's end.
    ramp_down_from: Option<u64>,
    repetition: u32,
    trajectory: Option<Box<Limb3Trajectory>>,
    reference: Option<Box<ReferenceTorque>>,
    reference_hint: usize,
    speed: FilteredDerivative<3>,
    offsets_rad: [f64; 3],
    /// Set-point of hold, jog, pause and training (admittance) modes.
    hold_rad: [f64; 3],
    jog_rad_per_s: [f64; 3],
    last_q: [f64; 3],
    /// Take the next reading as the new hold pose and speed origin (after a reset).
    resync_pose: bool,
    /// Device time of the reading the speed estimate last used.
    last_reading_time_s: f64,
    last_torque: [f64; 3],
    blend_from: [f64; 3],
    blend_ticks_left: u32,
    last_heartbeat_tick: u64,
    bws: BwsController,
    bws_options: BwsOptions,
    bws_force_n: f64,
    bws_force_ramp: ForceRamp,
    bws_recorded: Option<Box<RecordedPattern>>,
    /// Motor angle the BWS safe state holds, taken on the first tick of a stop.
    bws_hold_phi: Option<f64>,
    last_bws_phi: f64,
    bws_t_s: f64,
    /// The pattern's weight, fading in on a start or resume and out on a pause or stop.
    bws_fade: Fade,
    last_bws_torque: f64,
    /// Whether the BWS law has taken its starting point from the unit's first reading.
    bws_seeded: bool,
    /// Where the chair was then: the patterns move about it.
    bws_x_zero_m: f64,
    /// Device time of the last BWS reading, and what the law made of it.
    last_bws_reading_s: f64,
    last_bws_out: BwsControlOutput,
    pending_drops: u64,
    drops: DropCounters,
    commands: Consumer<EngineCommand>,
    samples: Producer<EngineSample>,
    events: Producer<EngineEvent>,
    garbage: Producer<Garbage>,
}

impl<D: Device> EngineCore<D> {
    pub fn new(device: D, config: EngineConfig) -> (Self, EngineQueues) {
        let (command_tx, command_rx) = rtrb::RingBuffer::new(COMMAND_QUEUE);
        let (sample_tx, sample_rx) = rtrb::RingBuffer::new(SAMPLE_QUEUE);
        let (event_tx, event_rx) = rtrb::RingBuffer::new(EVENT_QUEUE);
        let (garbage_tx, garbage_rx) = rtrb::RingBuffer::new(GARBAGE_QUEUE);
        let model = Limb3::new(config.model);
        let hold_gains = crate::control::limb3::PdGravityGains {
            kp: config.hold_kp,
            kd: config.hold_kd,
        };
        let kind = device.kind();
        let bws_gains = match device.bws_drive() {
            BwsDrive::Torque => config.bws_gains,
            BwsDrive::Speed => config.bws_speed_gains,
        };
        let core = Self {
            device,
            config,
            kind,
            mode: Mode::Idle,
            tick: 0,
            dt: 1.0 / config.tick_hz,
            supervisor: Supervisor::new(config.limits),
            model,
            hold: Limb3Controller::new(
                Limb3ControllerConfig::PdGravity(hold_gains),
                model,
                config.drive_limits,
            ),
            run: Limb3Controller::new(RunOptions::default().controller, model, config.drive_limits),
            run_options: RunOptions::default(),
            run_phase: RunPhase::Replay { started_tick: 0 },
            replay_t_s: 0.0,
            ramp_down_from: None,
            replay_report: (None, [0.0; 3]),
            repetition: 0,
            trajectory: None,
            reference: None,
            reference_hint: 0,
            speed: FilteredDerivative::new(VELOCITY_CUTOFF_HZ),
            offsets_rad: config.zero_offsets_rad,
            hold_rad: [0.0; 3],
            jog_rad_per_s: [0.0; 3],
            last_q: [0.0; 3],
            resync_pose: false,
            last_reading_time_s: 0.0,
            last_torque: [0.0; 3],
            blend_from: [0.0; 3],
            blend_ticks_left: 0,
            last_heartbeat_tick: 0,
            bws: BwsController::new(
                BwsControllerKind::PdCompensated,
                bws_gains,
                config.bws_model,
            ),
            bws_options: BwsOptions::default(),
            bws_force_n: 0.0,
            bws_force_ramp: ForceRamp::default(),
            bws_recorded: None,
            bws_hold_phi: None,
            last_bws_phi: 0.0,
            bws_t_s: 0.0,
            bws_fade: Fade::OFF,
            last_bws_torque: 0.0,
            bws_seeded: false,
            bws_x_zero_m: 0.0,
            last_bws_reading_s: f64::NAN,
            last_bws_out: BwsControlOutput::default(),
            pending_drops: 0,
            drops: DropCounters::default(),
            commands: command_rx,
            samples: sample_tx,
            events: event_tx,
            garbage: garbage_tx,
        };
        let queues = EngineQueues {
            commands: command_tx,
            samples: sample_rx,
            events: event_rx,
            garbage: garbage_rx,
        };
        (core, queues)
    }

    pub fn mode(&self) -> Mode {
        self.mode
    }

    pub fn tick_count(&self) -> u64 {
        self.tick
    }

    pub fn drops(&self) -> DropCounters {
        self.drops
    }

    pub fn device(&self) -> &D {
        &self.device
    }

    pub fn offsets_rad(&self) -> [f64; 3] {
        self.offsets_rad
    }

    /// One control period.
    pub fn tick(&mut self) {
        // Commands are taken inside each device's tick, after the reading, so a mode entered
        // now starts from the pose measured now.
        let sample = match self.kind {
            DeviceKind::Limb3 => self.tick_limb3(),
            DeviceKind::Bws => self.tick_bws(),
        };
        self.publish(sample);
        self.tick += 1;
    }

    fn drain_commands(&mut self) {
        for _ in 0..COMMANDS_PER_TICK {
            match self.commands.pop() {
                Ok(c) => self.handle(c),
                Err(_) => break,
            }
        }
    }

    fn handle(&mut self, command: EngineCommand) {
        match command {
            EngineCommand::Request(r) => self.request(r),
            EngineCommand::Heartbeat => self.last_heartbeat_tick = self.tick,
            EngineCommand::LoadTrajectory(t) => {
                if let Some(old) = self.trajectory.replace(t) {
                    self.discard(Garbage::Trajectory(old));
                }
            }
            EngineCommand::LoadReference(r) => {
                if let Some(old) = self.reference.replace(r) {
                    self.discard(Garbage::Reference(old));
                }
            }
            EngineCommand::ClearReference => {
                if let Some(old) = self.reference.take() {
                    self.discard(Garbage::Reference(old));
                }
            }
            EngineCommand::LoadBwsPattern(p) => {
                if let Some(old) = self.bws_recorded.replace(p) {
                    self.discard(Garbage::BwsPattern(old));
                }
            }
            EngineCommand::SetRunOptions(o) => {
                if matches!(self.mode, Mode::Run { .. }) {
                    self.emit(EngineEvent::Refused {
                        tick: self.tick,
                        reason: Refusal::NotIdle,
                    });
                } else {
                    self.run_options = o;
                    self.run =
                        Limb3Controller::new(o.controller, self.model, self.config.drive_limits);
                }
            }
            EngineCommand::SetBwsOptions(o) => {
                let running = matches!(
                    self.mode,
                    Mode::Bws
                        | Mode::Paused {
                            resume_to: Resumable::Bws,
                            ..
                        }
                );
                let same_motion = o.pattern == self.bws_options.pattern
                    && o.controller == self.bws_options.controller;
                if running && !same_motion {
                    // A new pattern or law mid-session would make the set-point jump; the
                    // support force may change (it ramps).
                    self.emit(EngineEvent::Refused {
                        tick: self.tick,
                        reason: Refusal::NotIdle,
                    });
                    return;
                }
                self.bws_options = o;
                if self.bws.kind() != o.controller {
                    self.bws =
                        BwsController::new(o.controller, self.bws_gains(), self.config.bws_model);
                    // Start from where the motor is, or the law would jump to phi_d = 0.
                    self.bws.reset(self.last_bws_phi);
                }
            }
            EngineCommand::Jog {
                joint,
                speed_rad_per_s,
            } => {
                if self.mode == Mode::Calibrate && joint < 3 && speed_rad_per_s.is_finite() {
                    let lim = self.config.jog_speed_max_rad_per_s;
                    self.jog_rad_per_s[joint] = speed_rad_per_s.clamp(-lim, lim);
                } else {
                    self.emit(EngineEvent::Refused {
                        tick: self.tick,
                        reason: Refusal::NotIdle,
                    });
                }
            }
            EngineCommand::NarrowLimits(limits) => {
                if matches!(self.mode, Mode::Idle | Mode::Calibrate) {
                    self.supervisor = Supervisor::new(self.config.limits.narrowed_by(&limits));
                } else {
                    self.emit(EngineEvent::Refused {
                        tick: self.tick,
                        reason: Refusal::NotIdle,
                    });
                }
            }
            EngineCommand::SetZero => {
                if self.mode == Mode::Calibrate {
                    for j in 0..3 {
                        self.offsets_rad[j] += self.last_q[j];
                        self.hold_rad[j] = 0.0;
                        self.last_q[j] = 0.0;
                    }
                    self.speed = FilteredDerivative::new(VELOCITY_CUTOFF_HZ);
                    self.emit(EngineEvent::ZeroSet {
                        tick: self.tick,
                        offsets_rad: self.offsets_rad,
                    });
                } else {
                    self.emit(EngineEvent::Refused {
                        tick: self.tick,
                        reason: Refusal::NotIdle,
                    });
                }
            }
        }
    }

    fn request(&mut self, request: Request) {
        if let (Request::StartRun { .. }, None) = (request, &self.trajectory) {
            self.emit(EngineEvent::NoTrajectory { tick: self.tick });
            return;
        }
        match transition(&self.mode, &request, self.kind, self.tick) {
            Ok(next) => self.enter(next),
            Err(reason) => self.emit(EngineEvent::Refused {
                tick: self.tick,
                reason,
            }),
        }
    }

    /// Enters `next`: prepares its state and starts the torque blend from what was applied.
    fn enter(&mut self, next: Mode) {
        let from = self.mode;
        if from == next {
            return;
        }
        self.mode = next;
        self.last_heartbeat_tick = self.tick;
        self.blend_from = self.last_torque;
        self.blend_ticks_left = (self.config.ramp_s * self.config.tick_hz).round() as u32;
        self.hold_rad = self.last_q;
        self.jog_rad_per_s = [0.0; 3];
        match next {
            Mode::Run { .. } if !matches!(from, Mode::Paused { .. }) => {
                self.repetition = 0;
                self.start_approach();
                self.run.reset();
                self.reference_hint = 0;
            }
            Mode::ProtectiveStop { cause, tick } => {
                // The safe state is reached within this tick: no blend.
                self.blend_ticks_left = 0;
                self.emit(EngineEvent::ProtectiveStop { tick, cause });
            }
            Mode::Idle if matches!(from, Mode::ProtectiveStop { .. }) => {
                self.supervisor.reset();
                // The limb may have moved while stopped: hold and estimate from the next
                // reading, not from the last one before the stop.
                self.resync_pose = true;
                // The explicit reset is also what reconnects a failed link.
                self.device.reset();
                self.bws_hold_phi = None;
                // The law starts again from where the motor is.
                self.bws.reset(self.last_bws_phi);
            }
            Mode::Bws if !matches!(from, Mode::Paused { .. }) => {
                // Keep the running law (its phi_d is where the motor is); only a change of
                // controller starts a new one, from the measured angle.
                if self.bws.kind() != self.bws_options.controller {
                    self.bws = BwsController::new(
                        self.bws_options.controller,
                        self.bws_gains(),
                        self.config.bws_model,
                    );
                    self.bws.reset(self.last_bws_phi);
                }
                // A new session starts its pattern at phase 0, unless the last one is still
                // fading out: then its phase goes on, or the set-point would jump.
                if self.bws_fade.is_off() {
                    self.bws_t_s = 0.0;
                }
            }
            _ => {}
        }
        match (from, next) {
            // From wherever the weight is, mid-fade or not: the set-point's position, speed
            // and acceleration stay continuous through any sequence of pauses and resumes.
            (_, Mode::Bws) => {
                self.bws_fade = self.bws_fade.towards(1.0, self.config.bws_fade_in_s);
            }
            (Mode::Bws, Mode::Idle | Mode::Paused { .. }) => {
                self.bws_fade = self.bws_fade.towards(0.0, self.config.bws_fade_in_s);
            }
            // The safe state takes over at once; the pattern is gone.
            (_, Mode::ProtectiveStop { .. }) => self.bws_fade = Fade::OFF,
            _ => {}
        }
        self.device.mode_changed(&next);
        self.emit(EngineEvent::ModeChanged {
            tick: self.tick,
            from,
            to: next,
        });
    }

    fn start_approach(&mut self) {
        let start = self
            .trajectory
            .as_ref()
            .map(|t| t.setpoint(0.0).q)
            .unwrap_or(self.last_q);
        let distance = (0..3)
            .map(|j| (start[j] - self.last_q[j]).abs())
            .fold(0.0, f64::max);
        let duration_s = (distance / self.config.approach_speed_rad_per_s).max(0.5);
        self.run_phase = RunPhase::Approach {
            from: self.last_q,
            started_tick: self.tick,
            duration_s,
        };
    }

    fn stop(&mut self, cause: StopCause) {
        if !matches!(self.mode, Mode::ProtectiveStop { .. }) {
            self.enter(Mode::ProtectiveStop {
                cause,
                tick: self.tick,
            });
        }
    }

    fn watchdog_expired(&self) -> bool {
        let motion = matches!(
            self.mode,
            Mode::Training { .. } | Mode::Run { .. } | Mode::Bws
        );
        let silent_s = (self.tick - self.last_heartbeat_tick) as f64 * self.dt;
        motion && silent_s > self.config.watchdog_s
    }

    fn pause_by_watchdog(&mut self) {
        let resume_to = match self.mode {
            Mode::Training { joints } => Resumable::Training { joints },
            Mode::Run { joints } => Resumable::Run { joints },
            _ => Resumable::Bws,
        };
        self.enter(Mode::Paused {
            resume_to,
            by_watchdog: true,
        });
    }

    fn tick_limb3(&mut self) -> EngineSample {
        let mut sample = EngineSample {
            tick: self.tick,
            t_s: self.tick as f64 * self.dt,
            ..Default::default()
        };
        let reading = match self.device.read() {
            Ok(Reading::Limb3(r)) if self.device.health().is_ok() => r,
            Err(error) => {
                self.stop(StopCause::Device { error });
                // The explicit reset that reconnects a failed link must still get through.
                self.drain_commands();
                return self.finish_off(sample);
            }
            _ => {
                self.stop(self.fault_cause());
                self.drain_commands();
                return self.finish_off(sample);
            }
        };
        if self.watchdog_expired() {
            self.pause_by_watchdog();
        }
        let mut q = [0.0; 3];
        for j in 0..3 {
            q[j] = reading.angle_rad[j] - self.offsets_rad[j];
        }
        let qd = if self.tick == 0 || std::mem::take(&mut self.resync_pose) {
            // Hold wherever the limb is found, and estimate speed from here on.
            self.hold_rad = q;
            self.speed.reset(q, [0.0; 3]);
            self.last_reading_time_s = reading.time_s;
            [0.0; 3]
        } else {
            // Differentiate over the device's own clock: a board whose frame arrives a tick
            // late, then two at once, must not read as a speed spike.
            let since = reading.time_s - self.last_reading_time_s;
            if since > 0.0 {
                self.last_reading_time_s = reading.time_s;
                self.speed.update(q, since)
            } else {
                self.speed.value()
            }
        };
        self.last_q = q;
        self.drain_commands();
        let mut sensors = reading;
        sensors.angle_rad = q;
        let tau_h: [f64; 3] = crate::device::sim::limb3::interaction_torque(
            &self.model,
            &self.config.cuffs,
            &sensors,
        );

        let (setpoint, tracked, out) = self.limb3_command(&q, &qd, &tau_h);
        let mut tau = out.tau;
        // Blend from the torque applied before the last mode change.
        if self.blend_ticks_left > 0 {
            let total = (self.config.ramp_s * self.config.tick_hz).round().max(1.0);
            let w = 1.0 - f64::from(self.blend_ticks_left) / total;
            for j in 0..3 {
                tau[j] = w * tau[j] + (1.0 - w) * self.blend_from[j];
            }
            self.blend_ticks_left -= 1;
        }

        let latched = matches!(self.mode, Mode::ProtectiveStop { .. });
        if !latched {
            let set = tracked.then_some(&setpoint.q);
            if let Some(cause) = self.supervisor.check_limb3(&sensors, &qd, &tau, set) {
                self.stop(cause);
            }
        }
        let actuation = match self.mode {
            Mode::ProtectiveStop { cause, .. } => self.safe_state(cause, &q, &qd, &tau_h),
            _ => Actuation::Limb3Torque { torque_nm: tau },
        };
        let applied = match actuation {
            Actuation::Limb3Torque { torque_nm } => torque_nm,
            _ => [0.0; 3],
        };
        if self.device.write(&actuation, self.dt).is_err() {
            self.stop(StopCause::DeviceFault);
        }
        self.last_torque = applied;
        sample.mode = self.mode_tag();
        sample.stop_latched = matches!(self.mode, Mode::ProtectiveStop { .. });
        let (traj_t_s, tau_ref) = std::mem::take(&mut self.replay_report);
        sample.limb = Limb3Signals {
            q_set: setpoint.q,
            q,
            e: std::array::from_fn(|j| setpoint.q[j] - q[j]),
            tau: applied,
            tau_position: out.tau_position,
            tau_force: out.tau_force,
            tau_h,
            tau_ref,
        };
        sample.qd = qd;
        sample.saturated = out.saturated;
        sample.traj_t_s = traj_t_s;
        sample.cuff_force_n = reading.cuff_force_n;
        sample
    }

    /// The set-point, whether it is a tracked trajectory, and the controller output.
    fn limb3_command(
        &mut self,
        q: &[f64; 3],
        qd: &[f64; 3],
        tau_h: &[f64; 3],
    ) -> (
        JointSetpoint,
        bool,
        crate::control::limb3::Limb3ControlOutput,
    ) {
        let dt = self.dt;
        let mut input = Limb3ControlInput {
            q: *q,
            qd: *qd,
            tau_h: *tau_h,
            dt,
            ..Default::default()
        };
        match self.mode {
            Mode::Run { joints } => {
                let (sp, tracked, tau_ref) = self.run_setpoint(joints);
                input.setpoint = sp;
                input.tau_ref = tau_ref;
                self.replay_report.1 = tau_ref;
                let out = self.run.step(&input);
                (sp, tracked, out)
            }
            Mode::Training { joints } => {
                // Admittance: the measured interaction torque moves the set-point of the
                // trained joints; the others hold.
                for j in 0..3 {
                    if joints.0[j] {
                        let lim = self.config.limits.joint_speed_max_rad_per_s[j];
                        let rate = (self.config.training_admittance[j] * tau_h[j]).clamp(-lim, lim);
                        self.hold_rad[j] += rate * dt;
                    }
                }
                input.setpoint = JointSetpoint {
                    q: self.hold_rad,
                    ..Default::default()
                };
                let out = self.hold.step(&input);
                (input.setpoint, false, out)
            }
            Mode::Calibrate => {
                for j in 0..3 {
                    self.hold_rad[j] += self.jog_rad_per_s[j] * dt;
                }
                input.setpoint = JointSetpoint {
                    q: self.hold_rad,
                    qd: self.jog_rad_per_s,
                    ..Default::default()
                };
                let out = self.hold.step(&input);
                (input.setpoint, false, out)
            }
            _ => {
                input.setpoint = JointSetpoint {
                    q: self.hold_rad,
                    ..Default::default()
                };
                let out = self.hold.step(&input);
                (input.setpoint, false, out)
            }
        }
    }

    /// Run: the approach, then the replay, repetition after repetition.
    fn run_setpoint(&mut self, joints: JointMask) -> (JointSetpoint, bool, [f64; 3]) {
        let Some(trajectory) = self.trajectory.as_deref() else {
            return (
                JointSetpoint {
                    q: self.hold_rad,
                    ..Default::default()
                },
                false,
                [0.0; 3],
            );
        };
        let elapsed = |started: u64, tick: u64, dt: f64| (tick - started) as f64 * dt;
        let mut sp;
        let mut tau_ref = [0.0; 3];
        match self.run_phase {
            RunPhase::Approach {
                from,
                started_tick,
                duration_s,
            } => {
                let target = trajectory.setpoint(0.0).q;
                let s = (elapsed(started_tick, self.tick, self.dt) / duration_s).min(1.0);
                // Minimum-jerk blend: zero speed and acceleration at both ends.
                let shape = s * s * s * (10.0 - 15.0 * s + 6.0 * s * s);
                let rate = (30.0 * s * s - 60.0 * s * s * s + 30.0 * s * s * s * s) / duration_s;
                sp = JointSetpoint::default();
                for j in 0..3 {
                    sp.q[j] = from[j] + (target[j] - from[j]) * shape;
                    sp.qd[j] = (target[j] - from[j]) * rate;
                }
                if s >= 1.0 {
                    self.run_phase = RunPhase::Replay {
                        started_tick: self.tick,
                    };
                    self.replay_t_s = 0.0;
                    self.ramp_down_from = None;
                }
            }
            RunPhase::Replay { started_tick } => {
                // The replay clock runs up to speed over the first `replay_ramp_s` and back
                // down to rest over the last, so a trajectory that starts or ends moving does
                // not make the set-point jump. A minimum-jerk ramp from full speed to rest
                // covers half of its duration at full speed, so the ramp-down starts when
                // that much trajectory time is left.
                let speed = self.run_options.speed;
                let ramp = self.config.replay_ramp_s;
                let t = self.replay_t_s;
                self.replay_report.0 = Some(t);
                let duration = trajectory.duration_s();
                if self.ramp_down_from.is_none() && duration - t <= speed * ramp / 2.0 {
                    self.ramp_down_from = Some(self.tick);
                }
                let (shape_in, slope_in) =
                    min_jerk(elapsed(started_tick, self.tick, self.dt), ramp);
                let (mut rate, mut rate_dot) = (speed * shape_in, speed * slope_in);
                let mut ramped_down = false;
                if let Some(from) = self.ramp_down_from {
                    let since_down = elapsed(from, self.tick, self.dt);
                    let (shape, slope) = min_jerk(since_down, ramp);
                    let down = speed * (1.0 - shape);
                    if down < rate {
                        (rate, rate_dot) = (down, -speed * slope);
                    }
                    ramped_down = since_down >= ramp;
                }
                sp = trajectory.setpoint(t);
                for j in 0..3 {
                    sp.qdd[j] = sp.qdd[j] * rate * rate + sp.qd[j] * rate_dot;
                    sp.qd[j] *= rate;
                }
                self.replay_t_s += rate * self.dt;
                if let Some(r) = self.reference.as_deref() {
                    tau_ref = r.at(t, &mut self.reference_hint).0;
                }
                if t >= duration - 1e-9 || ramped_down {
                    self.ramp_down_from = None;
                    self.repetition += 1;
                    if self.repetition >= self.run_options.repetitions.max(1) {
                        self.emit(EngineEvent::RunFinished {
                            tick: self.tick,
                            repetitions: self.repetition,
                        });
                        self.enter(Mode::Idle);
                    } else {
                        self.start_approach();
                        self.reference_hint = 0;
                    }
                }
            }
        }
        // Joints outside the mask hold where they were when the Run began.
        for j in 0..3 {
            if !joints.0[j] {
                sp.q[j] = self.hold_rad[j];
                sp.qd[j] = 0.0;
                sp.qdd[j] = 0.0;
            }
        }
        (sp, true, tau_ref)
    }

    /// The limb's safe state: hold the pose where it stopped (gravity-compensated PD) while
    /// the sensors can be trusted; drives off when they cannot.
    fn safe_state(
        &mut self,
        cause: StopCause,
        q: &[f64; 3],
        qd: &[f64; 3],
        tau_h: &[f64; 3],
    ) -> Actuation {
        let sensors_bad = matches!(
            cause,
            StopCause::SensorNotFinite
                | StopCause::SensorStale
                | StopCause::DeviceFault
                | StopCause::BoardFault { .. }
                | StopCause::Device { .. }
                | StopCause::LoadCellFrozen { .. }
        );
        if sensors_bad {
            return Actuation::Off;
        }
        let input = Limb3ControlInput {
            setpoint: JointSetpoint {
                q: self.hold_rad,
                ..Default::default()
            },
            q: *q,
            qd: *qd,
            tau_h: *tau_h,
            dt: self.dt,
            ..Default::default()
        };
        Actuation::Limb3Torque {
            torque_nm: self.hold.step(&input).tau,
        }
    }

    /// The BWS law's gains for the drive this unit has.
    fn bws_gains(&self) -> BwsGains {
        match self.device.bws_drive() {
            BwsDrive::Torque => self.config.bws_gains,
            BwsDrive::Speed => self.config.bws_speed_gains,
        }
    }

    /// Moves the BWS pattern and its fade on by `dt`. Faded out, the pattern's clock waits:
    /// a resume goes on from the same phase.
    fn advance_pattern(&mut self, dt: f64) {
        if dt <= 0.0 {
            return;
        }
        if !self.bws_fade.is_off() {
            self.bws_t_s += dt;
        }
        self.bws_fade.advance(dt);
    }

    /// Why a reading the engine cannot use stops it: the board's own fault bits when it set
    /// any, else a reading of the wrong kind.
    fn fault_cause(&self) -> StopCause {
        match self.device.health() {
            health if !health.is_ok() => StopCause::BoardFault {
                flags: health.fault_flags,
            },
            _ => StopCause::DeviceFault,
        }
    }

    /// The BWS unit's safe state: the motor holds the angle where the stop happened (the
    /// patient stays supported: PD on the motor angle with the Table 2 gains, plus the torque
    /// that holds the measured rope force); motor off only when the sensors cannot be trusted.
    fn bws_safe_state(
        &mut self,
        cause: StopCause,
        reading: &crate::device::BwsSensors,
        drive: BwsDrive,
    ) -> Actuation {
        if matches!(
            cause,
            StopCause::SensorNotFinite
                | StopCause::SensorStale
                | StopCause::DeviceFault
                | StopCause::BoardFault { .. }
                | StopCause::Device { .. }
        ) {
            return Actuation::Off;
        }
        let hold = *self.bws_hold_phi.get_or_insert(reading.phi_rad);
        let g = self.bws_gains();
        if drive == BwsDrive::Speed {
            // The drive's speed loop carries the load; the set speed only pulls the motor back.
            return Actuation::BwsSpeed {
                set_speed_rad_per_s: g.lambda_a * (hold - reading.phi_rad),
                support_force_n: self.bws_force_n,
            };
        }
        let c = self.config.bws_model.screw_ratio();
        let motor_torque_nm = g.k_a
            * (g.lambda_a * (hold - reading.phi_rad) - reading.phi_rad_per_s)
            - 2.0 * c * reading.support_force_n;
        Actuation::BwsTorque {
            motor_torque_nm,
            support_force_n: self.bws_force_n,
        }
    }

    fn finish_off(&mut self, mut sample: EngineSample) -> EngineSample {
        let _ = self.device.write(&Actuation::Off, self.dt);
        self.last_torque = [0.0; 3];
        sample.mode = self.mode_tag();
        sample.stop_latched = true;
        sample
    }

    fn tick_bws(&mut self) -> EngineSample {
        let mut sample = EngineSample {
            tick: self.tick,
            t_s: self.tick as f64 * self.dt,
            ..Default::default()
        };
        self.drain_commands();
        if self.watchdog_expired() {
            self.pause_by_watchdog();
        }
        // A speed-mode drive runs its own fast loop; the law's sub-steps are for torque.
        let drive = self.device.bws_drive();
        let n = match drive {
            BwsDrive::Torque => self.config.bws_substeps.max(1),
            BwsDrive::Speed => 1,
        };
        let h = self.dt / f64::from(n);
        for _ in 0..n {
            let reading = match self.device.read() {
                Ok(Reading::Bws(r)) if self.device.health().is_ok() => r,
                Err(error) => {
                    self.stop(StopCause::Device { error });
                    return self.finish_off(sample);
                }
                _ => {
                    self.stop(self.fault_cause());
                    return self.finish_off(sample);
                }
            };
            if !self.bws_seeded {
                // The unit may already carry a patient (or hold a wound-up motor): the law
                // starts from what the rope, the chair and the motor measure, as the seed's
                // bench zeroed its coordinates under the preload; otherwise its first
                // set-point would be a jump no drive can follow.
                self.bws_seeded = true;
                self.bws_x_zero_m = reading.x_m;
                self.bws_force_n = reading.support_force_n.max(0.0);
                self.bws_force_ramp = ForceRamp::settled_at(self.bws_force_n);
                self.bws.reset(reading.phi_rad);
                self.last_bws_phi = reading.phi_rad;
            }
            let target_force = match self.mode {
                Mode::Bws | Mode::Paused { .. } => self.bws_options.support_force_n,
                _ => self.bws_force_n,
            };
            // A speed-mode drive holds its set speed for as long as the board takes between
            // two frames, so there the law, the pattern and its envelopes run on the board's
            // clock: after a late tick the set-point is where the drive has carried the unit
            // meanwhile, not a tick behind it. A tick without a new frame moves nothing.
            let since = reading.time_s - self.last_bws_reading_s;
            self.last_bws_reading_s = reading.time_s;
            let step_s = match drive {
                BwsDrive::Speed if (0.0..MAX_BOARD_STEP_S).contains(&since) => since,
                _ => h,
            };
            self.bws_force_n = self.bws_force_ramp.advance(
                target_force,
                step_s,
                self.config.bws_force_rate_n_per_s,
            );
            // The pattern's clock runs a tick ahead of this step's set-point; a frame that
            // came late moves it on by the extra first.
            let ahead_s = step_s.min(h);
            self.advance_pattern(step_s - ahead_s);
            let envelope = self.bws_fade.envelope();
            let pattern = if self.bws_fade.is_off() {
                PassivePattern::Hold
            } else {
                self.bws_options.pattern
            };
            let raw = match (pattern, self.bws_recorded.as_deref()) {
                (PassivePattern::Recorded, Some(r)) => r.setpoint(self.bws_t_s),
                _ => pattern.setpoint(self.bws_t_s),
            };
            let mut sp = envelope.apply(&raw);
            sp.x_m += self.bws_x_zero_m;
            // No torque blend here: the same law runs in Idle and BWS, and it must see its
            // own output. Its inputs change smoothly instead (pattern fade-in, force ramp).
            // Once per new frame: a tick without one must not make eq. (12) integrate a
            // frozen state, and a tick with two must not lose one's worth of `phi_d`.
            let mut out = if step_s == 0.0 {
                self.last_bws_out
            } else {
                self.bws
                    .step(&reading.state(), &sp, self.bws_force_n, step_s)
            };
            self.last_bws_out = out;
            let set_speed = self.bws.set_speed(&out);
            if drive == BwsDrive::Speed {
                // No torque leaves the PC: the drive's current loop makes it.
                (out.m_z, out.m_z_pd, out.m_z_comp) = (0.0, 0.0, 0.0);
            }
            let m_z = out.m_z;
            if !matches!(self.mode, Mode::ProtectiveStop { .. }) {
                let following = match drive {
                    BwsDrive::Speed => self.supervisor.check_bws_following(out.e_a),
                    BwsDrive::Torque => None,
                };
                if let Some(cause) = self.supervisor.check_bws(&reading, m_z).or(following) {
                    self.stop(cause);
                }
            }
            let actuation = match self.mode {
                Mode::ProtectiveStop { cause, .. } => self.bws_safe_state(cause, &reading, drive),
                _ => match drive {
                    BwsDrive::Torque => Actuation::BwsTorque {
                        motor_torque_nm: m_z,
                        support_force_n: self.bws_force_n,
                    },
                    BwsDrive::Speed => Actuation::BwsSpeed {
                        set_speed_rad_per_s: set_speed,
                        support_force_n: self.bws_force_n,
                    },
                },
            };
            if self.device.write(&actuation, h).is_err() {
                self.stop(StopCause::DeviceFault);
            }
            self.last_bws_torque = if let Actuation::BwsTorque {
                motor_torque_nm, ..
            } = actuation
            {
                motor_torque_nm
            } else {
                0.0
            };
            self.advance_pattern(ahead_s);
            self.last_bws_phi = reading.phi_rad;
            sample.bws = BwsSignals::of_step(
                &sp,
                &reading.state(),
                reading.support_force_n,
                &out,
                self.last_bws_torque,
            );
        }
        sample.mode = self.mode_tag();
        sample.stop_latched = matches!(self.mode, Mode::ProtectiveStop { .. });
        sample
    }

    fn mode_tag(&self) -> ModeTag {
        match self.mode {
            Mode::Idle => ModeTag::Idle,
            Mode::Calibrate => ModeTag::Calibrate,
            Mode::Training { .. } => ModeTag::Training,
            Mode::Run { .. } => match self.run_phase {
                RunPhase::Approach { .. } => ModeTag::Approach,
                RunPhase::Replay { .. } => ModeTag::Run,
            },
            Mode::Bws => ModeTag::Bws,
            Mode::Paused { .. } => ModeTag::Paused,
            Mode::ProtectiveStop { .. } => ModeTag::ProtectiveStop,
        }
    }

    fn publish(&mut self, mut sample: EngineSample) {
        sample.dropped_before = self.pending_drops;
        match self.samples.push(sample) {
            Ok(()) => self.pending_drops = 0,
            Err(_) => {
                self.pending_drops += 1;
                self.drops.samples += 1;
            }
        }
    }

    fn emit(&mut self, event: EngineEvent) {
        if self.events.push(event).is_err() {
            self.drops.events += 1;
        }
    }

    fn discard(&mut self, g: Garbage) {
        if let Err(rtrb::PushError::Full(g)) = self.garbage.push(g) {
            // Nobody is collecting: freeing here is the lesser evil than leaking.
            self.drops.garbage += 1;
            drop(g);
        }
    }
}

/// Minimum-jerk ramp `10s^3 - 15s^4 + 6s^5` of `t` over `duration`, with its time derivative.
fn min_jerk(t: f64, duration: f64) -> (f64, f64) {
    if duration <= 0.0 || t >= duration {
        return (1.0, 0.0);
    }
    let s = (t / duration).max(0.0);
    let shape = s * s * s * (10.0 - 15.0 * s + 6.0 * s * s);
    let rate = 30.0 * s * s * (1.0 - s) * (1.0 - s) / duration;
    (shape, rate)
}

/// A smooth weight on a set-point and its first three time derivatives: `w(t) p(t)` with
/// the product rule up to the third derivative, which the BWS law needs.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Envelope {
    w: f64,
    w1: f64,
    w2: f64,
    w3: f64,
}

impl Envelope {
    fn apply(&self, p: &PassiveSetpoint) -> PassiveSetpoint {
        let Self { w, w1, w2, w3 } = *self;
        PassiveSetpoint {
            x_m: w * p.x_m,
            v_m_per_s: w1 * p.x_m + w * p.v_m_per_s,
            a_m_per_s2: w2 * p.x_m + 2.0 * w1 * p.v_m_per_s + w * p.a_m_per_s2,
            jerk_m_per_s3: w3 * p.x_m
                + 3.0 * w2 * p.v_m_per_s
                + 3.0 * w1 * p.a_m_per_s2
                + w * p.jerk_m_per_s3,
        }
    }
}

/// A weight moving to 0 or 1 along the quintic that starts at its current value, rate and
/// acceleration and arrives at rest: from rest it is the minimum-jerk smoothstep; from
/// mid-fade (a resume during a pause's fade-out) it turns round without a kink.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Fade {
    elapsed_s: f64,
    duration_s: f64,
    target: f64,
    coefficients: [f64; 6],
}

impl Fade {
    /// At rest at 0: no pattern.
    const OFF: Self = Self {
        elapsed_s: 0.0,
        duration_s: 0.0,
        target: 0.0,
        coefficients: [0.0; 6],
    };

    fn towards(&self, target: f64, duration_s: f64) -> Self {
        let now = self.envelope();
        let (x0, v0, a0) = (now.w, now.w1, now.w2);
        let t = duration_s;
        if t <= 0.0 {
            return Self {
                target,
                ..Self::OFF
            };
        }
        let dx = target - x0;
        Self {
            elapsed_s: 0.0,
            duration_s: t,
            target,
            coefficients: [
                x0,
                v0,
                a0 / 2.0,
                (20.0 * dx - 12.0 * v0 * t - 3.0 * a0 * t * t) / (2.0 * t.powi(3)),
                (-30.0 * dx + 16.0 * v0 * t + 3.0 * a0 * t * t) / (2.0 * t.powi(4)),
                (12.0 * dx - 6.0 * v0 * t - a0 * t * t) / (2.0 * t.powi(5)),
            ],
        }
    }

    fn envelope(&self) -> Envelope {
        if self.elapsed_s >= self.duration_s {
            return Envelope {
                w: self.target,
                w1: 0.0,
                w2: 0.0,
                w3: 0.0,
            };
        }
        let [c0, c1, c2, c3, c4, c5] = self.coefficients;
        let t = self.elapsed_s;
        Envelope {
            w: c0 + t * (c1 + t * (c2 + t * (c3 + t * (c4 + t * c5)))),
            w1: c1 + t * (2.0 * c2 + t * (3.0 * c3 + t * (4.0 * c4 + t * 5.0 * c5))),
            w2: 2.0 * c2 + t * (6.0 * c3 + t * (12.0 * c4 + t * 20.0 * c5)),
            w3: 6.0 * c3 + t * (24.0 * c4 + t * 60.0 * c5),
        }
    }

    fn advance(&mut self, h: f64) {
        self.elapsed_s = (self.elapsed_s + h).min(self.duration_s);
    }

    /// Faded out and at rest.
    fn is_off(&self) -> bool {
        self.target == 0.0 && self.elapsed_s >= self.duration_s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A fade driven through start, a stop before the fade-in has finished, a resume
    /// mid-fade-out: the weighted set-point's derivatives match finite differences
    /// everywhere except the jerk at the switches, and position, speed and acceleration
    /// never jump.
    #[test]
    fn fades_turn_round_mid_way_with_continuous_derivatives() {
        let pattern = PassivePattern::PatientGait;
        let h = 1e-4;
        let mut fade = Fade::OFF.towards(1.0, 2.0);
        let mut trace = Vec::new();
        for k in 0..45_000 {
            let t = f64::from(k) * h;
            if k == 12_000 {
                fade = fade.towards(0.0, 2.0);
            }
            if k == 20_000 {
                fade = fade.towards(1.0, 2.0);
            }
            trace.push(fade.envelope().apply(&pattern.setpoint(t)));
            fade.advance(h);
        }
        for w in trace.windows(3) {
            let (lo, mid, hi) = (w[0], w[1], w[2]);
            assert!(((hi.x_m - lo.x_m) / (2.0 * h) - mid.v_m_per_s).abs() < 1e-6);
            assert!(((hi.v_m_per_s - lo.v_m_per_s) / (2.0 * h) - mid.a_m_per_s2).abs() < 1e-4);
        }
        // From rest it is the minimum-jerk smoothstep: half-way at half the time.
        let mut half = Fade::OFF.towards(1.0, 2.0);
        half.advance(1.0);
        assert!((half.envelope().w - 0.5).abs() < 1e-12);
        assert_eq!(trace[0].v_m_per_s, 0.0);
        assert_eq!(trace[44_999], pattern.setpoint(44_999.0 * h));
        let mut out = Fade::OFF.towards(1.0, 2.0).towards(0.0, 0.0);
        out.advance(h);
        assert!(out.is_off());
    }

    #[test]
    fn force_ramp_is_smooth_and_keeps_its_peak_rate() {
        let mut r = ForceRamp::default();
        let dt = 5e-5;
        let mut last = 0.0;
        let mut peak: f64 = 0.0;
        for _ in 0..200_000 {
            let f = r.advance(300.0, dt, 200.0);
            peak = peak.max((f - last) / dt);
            last = f;
        }
        assert!((last - 300.0).abs() < 1e-9);
        assert!((peak - 200.0).abs() < 1.0, "{peak}");
        // A new target mid-way re-plans from the current force, without a jump.
        let before = r.advance(300.0, dt, 200.0);
        let after = r.advance(100.0, dt, 200.0);
        assert!((after - before).abs() < 1e-6);
    }

    #[test]
    fn min_jerk_goes_from_rest_to_one() {
        assert_eq!(min_jerk(0.0, 0.5), (0.0, 0.0));
        assert_eq!(min_jerk(0.5, 0.5), (1.0, 0.0));
        let (mid, rate) = min_jerk(0.25, 0.5);
        assert!((mid - 0.5).abs() < 1e-12 && (rate - 1.875 / 0.5).abs() < 1e-12);
    }
}

/// A minimum-jerk ramp of the support force toward a target, re-planned from where it is
/// whenever the target changes; its peak rate is the configured rate.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct ForceRamp {
    from_n: f64,
    to_n: f64,
    elapsed_s: f64,
    duration_s: f64,
    now_n: f64,
}

impl ForceRamp {
    /// Already at `force_n`, not moving.
    fn settled_at(force_n: f64) -> Self {
        Self {
            from_n: force_n,
            to_n: force_n,
            elapsed_s: 0.0,
            duration_s: 0.0,
            now_n: force_n,
        }
    }

    fn advance(&mut self, target_n: f64, dt: f64, peak_rate_n_per_s: f64) -> f64 {
        if target_n != self.to_n {
            // 1.875 is the peak of the minimum-jerk speed profile over its mean.
            let duration = 1.875 * (target_n - self.now_n).abs() / peak_rate_n_per_s.max(1e-9);
            *self = Self {
                from_n: self.now_n,
                to_n: target_n,
                elapsed_s: 0.0,
                duration_s: duration,
                now_n: self.now_n,
            };
        }
        self.elapsed_s += dt;
        let (shape, _) = min_jerk(self.elapsed_s, self.duration_s);
        self.now_n = self.from_n + (self.to_n - self.from_n) * shape;
        self.now_n
    }
}
