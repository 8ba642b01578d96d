//! The engine tick by tick on simulated devices: every mode and transition, every
//! supervisor trigger with the tick at which the device went safe, gaps in the sample
//! stream, and Training followed by Run against the offline simulation.

// Tests may panic: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use rehab_console::control::trajectory::{Limb3Trajectory, PassivePattern, RecordedPattern};
use rehab_console::device::sim::bws::{BwsSim, BwsSimConfig};
use rehab_console::device::sim::device::{SimBwsDevice, SimLimb3Device};
use rehab_console::device::sim::disturbance::DisturbanceSpec;
use rehab_console::device::sim::limb3::{Limb3Sim, Limb3SimConfig};
use rehab_console::device::{Actuation, Device, DeviceError, DeviceHealth, DeviceKind, Reading};
use rehab_console::engine::core::{
    BwsOptions, EngineCommand, EngineConfig, EngineCore, EngineEvent, EngineQueues, EngineSample,
    ModeTag, RunOptions, SAMPLE_QUEUE,
};
use rehab_console::engine::mode::{JointMask, Mode, Refusal, Request};
use rehab_console::engine::recording::{reference_torque, trained_trajectory};
use rehab_console::engine::supervisor::StopCause;
use rehab_console::model::bws::BwsState;

/// A simulated limb whose readings can be poisoned from a given tick on.
struct Faulty {
    inner: SimLimb3Device,
    reads: u64,
    nan_from: Option<u64>,
    frozen_from: Option<u64>,
    unplugged_from: Option<u64>,
    fault_from: Option<u64>,
    frozen: Option<Reading>,
}

impl Faulty {
    fn new(inner: SimLimb3Device) -> Self {
        Self {
            inner,
            reads: 0,
            nan_from: None,
            frozen_from: None,
            unplugged_from: None,
            fault_from: None,
            frozen: None,
        }
    }
}

impl Device for Faulty {
    fn kind(&self) -> DeviceKind {
        DeviceKind::Limb3
    }
    fn read(&mut self) -> Result<Reading, DeviceError> {
        let k = self.reads;
        self.reads += 1;
        if self.unplugged_from.is_some_and(|t| k >= t) {
            return Err(DeviceError::LinkLost);
        }
        let mut r = self.inner.read()?;
        if self.frozen_from.is_some_and(|t| k >= t) {
            return Ok(*self.frozen.get_or_insert(r));
        }
        if let (Some(t), Reading::Limb3(s)) = (self.nan_from, &mut r) {
            if k >= t {
                s.angle_rad[1] = f64::NAN;
            }
        }
        Ok(r)
    }
    fn write(&mut self, a: &Actuation, dt: f64) -> Result<(), DeviceError> {
        self.inner.write(a, dt)
    }
    fn health(&self) -> DeviceHealth {
        // An over-temperature flag from the board, from a given read on.
        DeviceHealth {
            fault_flags: u32::from(self.fault_from.is_some_and(|t| self.reads > t)) * 0x4,
        }
    }
}

fn limb(
    disturbances: Vec<DisturbanceSpec>,
    q0: [f64; 3],
    target: Option<&Limb3Trajectory>,
) -> SimLimb3Device {
    let config = Limb3SimConfig {
        disturbances,
        ..Default::default()
    };
    SimLimb3Device::new(Limb3Sim::new(config, target, q0, [0.0; 3]).unwrap())
}

struct Rig<D: Device> {
    core: EngineCore<D>,
    q: EngineQueues,
    samples: Vec<EngineSample>,
    events: Vec<EngineEvent>,
}

impl<D: Device> Rig<D> {
    fn new(device: D, config: EngineConfig) -> Self {
        let (core, q) = EngineCore::new(device, config);
        Self {
            core,
            q,
            samples: Vec::new(),
            events: Vec::new(),
        }
    }

    fn send(&mut self, c: EngineCommand) {
        self.q.commands.push(c).unwrap();
    }

    fn request(&mut self, r: Request) {
        self.send(EngineCommand::Request(r));
    }

    /// Runs `n` ticks with a heartbeat every 100 ms, collecting everything.
    fn run(&mut self, n: u64, heartbeat: bool) {
        for k in 0..n {
            if heartbeat && k % 100 == 0 {
                self.send(EngineCommand::Heartbeat);
            }
            self.core.tick();
            self.drain();
        }
    }

    fn drain(&mut self) {
        while let Ok(s) = self.q.samples.pop() {
            self.samples.push(s);
        }
        while let Ok(e) = self.q.events.pop() {
            self.events.push(e);
        }
    }

    fn stop_event(&self) -> Option<(u64, StopCause)> {
        self.events.iter().find_map(|e| match e {
            EngineEvent::ProtectiveStop { tick, cause } => Some((*tick, *cause)),
            _ => None,
        })
    }

    fn sample_at(&self, tick: u64) -> &EngineSample {
        self.samples.iter().find(|s| s.tick == tick).unwrap()
    }
}

/// The last second of a BWS run: two gait cycles, over which the rope force's swing with the
/// gait averages out.
struct BwsLastSecond {
    mean_support_force: f64,
    x_d_swing: f64,
    peak_passive_error: f64,
}

fn last_second_of_bws(samples: &[EngineSample]) -> BwsLastSecond {
    let last = &samples[samples.len() - 1000..];
    let x_d = || last.iter().map(|s| s.bws.x_d);
    BwsLastSecond {
        mean_support_force: last.iter().map(|s| s.bws.support_force).sum::<f64>()
            / last.len() as f64,
        x_d_swing: x_d().fold(f64::NEG_INFINITY, f64::max) - x_d().fold(f64::INFINITY, f64::min),
        peak_passive_error: last.iter().map(|s| s.bws.e_p.abs()).fold(0.0, f64::max),
    }
}

fn hip_sine(duration_s: f64) -> Limb3Trajectory {
    Limb3Trajectory::named("hip-sine", duration_s).unwrap()
}

#[test]
fn e_stop_is_honoured_within_one_tick_and_latches_until_reset() {
    let mut rig = Rig::new(limb(vec![], [0.0; 3], None), EngineConfig::default());
    rig.send(EngineCommand::LoadTrajectory(Box::new(hip_sine(8.0))));
    rig.request(Request::StartRun {
        joints: JointMask::ALL,
    });
    rig.run(1500, true);
    assert!(matches!(rig.core.mode(), Mode::Run { .. }));
    rig.request(Request::EStop);
    rig.run(1, true);
    let (tick, cause) = rig.stop_event().unwrap();
    assert_eq!((tick, cause), (1500, StopCause::EStop));
    let s = rig.sample_at(1500);
    assert_eq!(s.mode, ModeTag::ProtectiveStop);
    assert!(s.stop_latched);
    // Latched: a new Run is refused, the pose is held.
    rig.request(Request::StartRun {
        joints: JointMask::ALL,
    });
    rig.run(500, true);
    assert!(rig.events.iter().any(|e| matches!(
        e,
        EngineEvent::Refused {
            reason: Refusal::StopLatched,
            ..
        }
    )));
    let held = rig.sample_at(1500).limb.q[0];
    let later = rig.samples.last().unwrap().limb.q[0];
    assert!((later - held).abs() < 0.02, "held {held}, later {later}");
    rig.request(Request::ResetStop);
    rig.run(1, true);
    assert_eq!(rig.core.mode(), Mode::Idle);
}

#[test]
fn a_joint_pushed_past_its_limit_stops_at_the_crossing_tick() {
    let mut config = EngineConfig::default();
    config.limits.joint_max_rad[0] = 0.1;
    let mut rig = Rig::new(limb(vec![], [0.0; 3], None), config);
    rig.request(Request::Calibrate);
    rig.run(10, true);
    rig.send(EngineCommand::Jog {
        joint: 0,
        speed_rad_per_s: 0.5,
    });
    rig.run(2000, true);
    let (tick, cause) = rig.stop_event().unwrap();
    let StopCause::JointLimit {
        joint: 0,
        angle_rad,
    } = cause
    else {
        panic!("{cause:?}")
    };
    assert!(angle_rad > 0.1);
    // The tick before was inside the range, the stop tick is the first outside.
    assert!(rig.sample_at(tick - 1).limb.q[0] <= 0.1);
    assert!(rig.sample_at(tick).limb.q[0] > 0.1);
    assert_eq!(rig.sample_at(tick).mode, ModeTag::ProtectiveStop);
}

#[test]
fn a_force_spike_ends_the_movement_on_the_tick_it_is_measured() {
    // 45 N on the shank cuff from t = 1 s: above the 40 N interaction limit, inside the
    // 49 N range of the cell.
    let spike = DisturbanceSpec::ConstantForce {
        link: 1,
        force_n: [0.0, -45.0],
        start_s: 1.0,
        end_s: 2.0,
    };
    let mut rig = Rig::new(limb(vec![spike], [0.0; 3], None), EngineConfig::default());
    rig.send(EngineCommand::LoadTrajectory(Box::new(hip_sine(8.0))));
    rig.request(Request::StartRun {
        joints: JointMask::ALL,
    });
    rig.run(1500, true);
    let (tick, cause) = rig.stop_event().unwrap();
    assert!(
        matches!(cause, StopCause::InteractionForce { cuff: 1, .. }),
        "{cause:?}"
    );
    // The force is on from t = 1 s; tick 1000 reads the state at exactly 1 s.
    assert_eq!(tick, 1000);
}

#[test]
fn a_nan_sensor_turns_the_drives_off_on_that_tick() {
    let mut device = Faulty::new(limb(vec![], [0.0; 3], None));
    device.nan_from = Some(700);
    let mut rig = Rig::new(device, EngineConfig::default());
    rig.run(1000, true);
    assert_eq!(rig.stop_event(), Some((700, StopCause::SensorNotFinite)));
    assert_eq!(rig.sample_at(700).limb.tau, [0.0; 3]);
    assert!(
        rig.sample_at(699).limb.tau[0].abs() > 0.1,
        "holding against gravity before"
    );
}

#[test]
fn frozen_load_cells_and_a_pulled_cable_are_caught() {
    let mut device = Faulty::new(limb(vec![], [0.0; 3], None));
    device.frozen_from = Some(300);
    let mut rig = Rig::new(device, EngineConfig::default());
    rig.run(600, true);
    // A frozen reading is also stale (its device time stops): caught after 2 ticks.
    assert_eq!(rig.stop_event(), Some((302, StopCause::SensorStale)));

    let mut device = Faulty::new(limb(vec![], [0.0; 3], None));
    device.unplugged_from = Some(250);
    let mut rig = Rig::new(device, EngineConfig::default());
    rig.run(300, true);
    assert_eq!(
        rig.stop_event(),
        Some((
            250,
            StopCause::Device {
                error: DeviceError::LinkLost
            }
        ))
    );
    assert_eq!(rig.sample_at(250).limb.tau, [0.0; 3]);
}

#[test]
fn a_silent_client_pauses_a_run_and_holds() {
    let mut rig = Rig::new(limb(vec![], [0.0; 3], None), EngineConfig::default());
    rig.send(EngineCommand::LoadTrajectory(Box::new(hip_sine(20.0))));
    rig.request(Request::StartRun {
        joints: JointMask::ALL,
    });
    rig.run(1, true);
    rig.run(2000, false);
    let paused = rig
        .events
        .iter()
        .find_map(|e| match e {
            EngineEvent::ModeChanged {
                tick,
                to: Mode::Paused {
                    by_watchdog: true, ..
                },
                ..
            } => Some(*tick),
            _ => None,
        })
        .unwrap();
    // Heartbeat at tick 0, watchdog 0.5 s: the first tick more than 500 ms later.
    assert_eq!(paused, 501);
    let a = rig.sample_at(paused + 1000).limb.q[0];
    let b = rig.samples.last().unwrap().limb.q[0];
    assert!((a - b).abs() < 0.01, "holds after pausing: {a} vs {b}");
    rig.request(Request::Resume);
    rig.run(10, true);
    assert!(matches!(rig.core.mode(), Mode::Run { .. }));
}

#[test]
fn mode_changes_blend_torque_so_nothing_jumps() {
    let mut rig = Rig::new(
        limb(vec![], [0.2, -0.3, 0.1], None),
        EngineConfig::default(),
    );
    rig.run(500, true);
    rig.send(EngineCommand::LoadTrajectory(Box::new(hip_sine(6.0))));
    rig.request(Request::StartRun {
        joints: JointMask::ALL,
    });
    rig.run(3000, true);
    // Stopped mid-swing, at speed.
    rig.request(Request::Stop);
    rig.run(500, true);
    let step = |k: usize| {
        (0..3)
            .map(|j| (rig.samples[k].limb.tau[j] - rig.samples[k - 1].limb.tau[j]).abs())
            .fold(0.0, f64::max)
    };
    // Every change of mode or of Run phase (Idle -> Approach -> Run -> Idle).
    let changes: Vec<usize> = (1..rig.samples.len())
        .filter(|&k| rig.samples[k].mode != rig.samples[k - 1].mode)
        .collect();
    assert_eq!(changes.len(), 3, "{changes:?}");
    for &k in &changes {
        let worst = (k..(k + 10).min(rig.samples.len()))
            .map(step)
            .fold(0.0, f64::max);
        // A tenth of a newton-metre per millisecond: a 15 Nm drive needs 150 ms to swing
        // through its range at that slew.
        assert!(
            worst < 0.1,
            "torque step {worst} Nm within 10 ticks of the change at tick {k}"
        );
    }
}

#[test]
fn calibration_zeroes_the_current_pose() {
    let mut rig = Rig::new(
        limb(vec![], [0.15, -0.2, 0.05], None),
        EngineConfig::default(),
    );
    // Idle holds from the first tick; give the hold time to settle, then calibrate.
    rig.run(500, true);
    rig.request(Request::Calibrate);
    rig.run(500, true);
    rig.send(EngineCommand::SetZero);
    rig.run(200, true);
    let offsets = rig
        .events
        .iter()
        .find_map(|e| match e {
            EngineEvent::ZeroSet { offsets_rad, .. } => Some(*offsets_rad),
            _ => None,
        })
        .unwrap();
    assert!(
        (offsets[0] - 0.15).abs() < 0.01 && (offsets[1] + 0.2).abs() < 0.01,
        "{offsets:?}"
    );
    let q = rig.samples.last().unwrap().limb.q;
    assert!(q.iter().all(|v| v.abs() < 0.01), "{q:?}");
    // Jog and SetZero are for Calibrate only.
    rig.request(Request::Stop);
    rig.run(1, true);
    rig.send(EngineCommand::SetZero);
    rig.run(1, true);
    assert!(rig.events.iter().any(|e| matches!(
        e,
        EngineEvent::Refused {
            reason: Refusal::NotIdle,
            ..
        }
    )));
}

#[test]
fn illegal_requests_are_refused_and_a_run_without_trajectory_is_named() {
    let mut rig = Rig::new(limb(vec![], [0.0; 3], None), EngineConfig::default());
    rig.request(Request::StartRun {
        joints: JointMask::ALL,
    });
    rig.request(Request::StartBws);
    rig.request(Request::Resume);
    rig.run(1, true);
    assert!(rig
        .events
        .iter()
        .any(|e| matches!(e, EngineEvent::NoTrajectory { tick: 0 })));
    assert!(rig.events.iter().any(|e| matches!(
        e,
        EngineEvent::Refused {
            reason: Refusal::WrongDevice,
            ..
        }
    )));
    assert!(rig.events.iter().any(|e| matches!(
        e,
        EngineEvent::Refused {
            reason: Refusal::NotPaused,
            ..
        }
    )));
    assert_eq!(rig.core.mode(), Mode::Idle);
}

#[test]
fn a_stalled_recorder_sees_a_gap_not_silence() {
    let (mut core, mut q) = EngineCore::new(limb(vec![], [0.0; 3], None), EngineConfig::default());
    for _ in 0..SAMPLE_QUEUE + 25 {
        core.tick();
    }
    assert_eq!(core.drops().samples, 25);
    let mut got = Vec::new();
    while let Ok(s) = q.samples.pop() {
        got.push(s);
    }
    assert_eq!(got.len(), SAMPLE_QUEUE);
    core.tick();
    let next = q.samples.pop().unwrap();
    assert_eq!(next.dropped_before, 25);
    assert_eq!(next.tick, (SAMPLE_QUEUE + 25) as u64);
}

#[test]
fn run_repeats_and_finishes_back_in_idle() {
    let mut rig = Rig::new(limb(vec![], [0.0; 3], None), EngineConfig::default());
    rig.send(EngineCommand::LoadTrajectory(Box::new(hip_sine(2.0))));
    rig.send(EngineCommand::SetRunOptions(RunOptions {
        repetitions: 2,
        speed: 2.0,
        ..Default::default()
    }));
    rig.request(Request::StartRun {
        joints: JointMask::ALL,
    });
    rig.run(5000, true);
    let finished = rig.events.iter().find_map(|e| match e {
        EngineEvent::RunFinished { repetitions, tick } => Some((*repetitions, *tick)),
        _ => None,
    });
    let (reps, tick) = finished.unwrap();
    assert_eq!(reps, 2);
    assert_eq!(rig.core.mode(), Mode::Idle);
    // Each replay of 2 s at double speed takes 1 s plus what the ramps in and out cost
    // (half of each 0.5 s ramp), after an approach of 0.5 s.
    let replayed = rig
        .samples
        .iter()
        .filter(|s| s.mode == ModeTag::Run)
        .count();
    assert!(
        (2 * 1400..=2 * 1700).contains(&replayed),
        "{replayed} replay ticks, finished at {tick}"
    );
    // Both replays reached the trajectory's end.
    let end = hip_sine(2.0).setpoint(2.0).q[0];
    let last_set = rig
        .samples
        .iter()
        .rfind(|s| s.mode == ModeTag::Run)
        .unwrap()
        .limb
        .q_set[0];
    assert!((last_set - end).abs() < 1e-3, "{last_set} vs {end}");
}

/// Training with the simulated therapist's hand, then a Run replaying what was recorded.
#[test]
fn trained_trajectory_replays_within_bound_of_the_offline_simulation() {
    let target = Limb3Trajectory::gait(4.0, 0.6, 8.0);
    let start = target.setpoint(0.0).q;
    let hand = DisturbanceSpec::GuidingHand {
        links: [true, true, true],
        stiffness_n_per_m: 400.0,
        damping_ns_per_m: 10.0,
        max_force_n: 30.0,
        start_s: 0.5,
    };
    let mut rig = Rig::new(
        limb(vec![hand], start, Some(&target)),
        EngineConfig::default(),
    );
    rig.run(500, true);
    rig.request(Request::StartTraining {
        joints: JointMask::ALL,
    });
    rig.run(8000, true);
    rig.request(Request::Stop);
    rig.run(1, true);
    let trained: Vec<&EngineSample> = rig
        .samples
        .iter()
        .filter(|s| s.mode == ModeTag::Training)
        .collect();
    assert!(trained.len() > 7900);
    // The hand moved the limb along the gait (the trained motion is not a still pose).
    let swing = trained
        .iter()
        .map(|s| s.limb.q[1])
        .fold(f64::NEG_INFINITY, f64::max)
        - trained
            .iter()
            .map(|s| s.limb.q[1])
            .fold(f64::INFINITY, f64::min);
    assert!(swing > 0.4, "knee swing {swing} rad");
    // What a recorder keeps: every 20th tick (50 Hz), times from 0.
    let table = trained_trajectory(&rig.samples, 20).unwrap();
    assert_eq!(table.time_s[0], 0.0);
    assert!((table.time_s[1] - 0.02).abs() < 1e-9);
    let replay = Limb3Trajectory::from_table(&table).unwrap();

    // The same replay offline, on the same kind of plant, with no hand.
    let duration = replay.duration_s();
    let offline = {
        let mut s = rehab_console::scenario::limb3::Limb3Scenario::new(
            RunOptions::default().controller,
            replay.clone(),
            duration,
        );
        s.sim.disturbances.clear();
        rehab_console::scenario::limb3::run_limb3(&s, |_| {})
            .unwrap()
            .metrics
            .ise_rad2_s
    };

    let final_pose = rig.samples.last().unwrap().limb.q;
    let mut run = Rig::new(limb(vec![], final_pose, None), EngineConfig::default());
    run.send(EngineCommand::LoadTrajectory(Box::new(replay)));
    run.request(Request::StartRun {
        joints: JointMask::ALL,
    });
    run.run(12_000, true);
    println!("{:?}", run.events);
    let replayed: Vec<&EngineSample> = run
        .samples
        .iter()
        .filter(|s| s.mode == ModeTag::Run)
        .collect();
    let dt = 1e-3;
    let mut ise = [0.0; 3];
    for s in &replayed {
        for j in 0..3 {
            ise[j] += s.limb.e[j] * s.limb.e[j] * dt;
        }
    }
    for j in 0..3 {
        // Stated bound: within a factor of 2 of the offline ISE, or 2e-6 rad^2 s.
        assert!(
            ise[j] < 2.0 * offline[j] + 2e-6,
            "joint {j}: engine {} vs offline {}",
            ise[j],
            offline[j]
        );
        assert!(
            ise[j] > 0.25 * offline[j],
            "joint {j}: engine {} vs offline {}",
            ise[j],
            offline[j]
        );
    }
}

/// The BWS set-point never jumps (per tick it moves at most as fast as the gait, ~0.08 m/s)
/// and the motor torque stays under the supervisor's limit throughout.
fn assert_smooth_bws_setpoint(samples: &[EngineSample]) {
    let limits = EngineConfig::default().limits;
    let mut worst_step = 0.0f64;
    for w in samples.windows(2) {
        worst_step = worst_step.max((w[1].bws.x_d - w[0].bws.x_d).abs());
        assert!(w[1].bws.m_z.abs() < limits.bws_motor_torque_max_nm);
    }
    assert!(
        worst_step < 2e-4,
        "set-point jumped {worst_step} m in one tick"
    );
}

/// The simulated BWS unit supporting `support_force_n` with the healthy-gait pattern,
/// just started.
fn bws_rig_started(support_force_n: f64) -> Rig<SimBwsDevice> {
    let sim = BwsSim::new(BwsSimConfig::default(), BwsState::default());
    let mut rig = Rig::new(SimBwsDevice::new(sim), EngineConfig::default());
    rig.send(EngineCommand::SetBwsOptions(BwsOptions {
        support_force_n,
        pattern: PassivePattern::HealthyGait,
        ..Default::default()
    }));
    rig.request(Request::StartBws);
    rig
}

#[test]
fn bws_holds_a_ramped_support_force_and_follows_its_pattern() {
    let mut rig = bws_rig_started(300.0);
    rig.run(5000, true);
    assert_eq!(rig.core.mode(), Mode::Bws);
    // The rope force swings with the gait (the chair's mass accelerates); its mean over the
    // last second, two gait cycles, is the support.
    let last = last_second_of_bws(&rig.samples);
    let mean = last.mean_support_force;
    assert!((mean - 300.0).abs() < 5.0, "{mean}");
    let late_error = rig
        .samples
        .iter()
        .skip(3000)
        .map(|s| s.bws.e_p.abs())
        .fold(0.0, f64::max);
    assert!(late_error < 1e-4, "passive error {late_error} m");
    // No jump in motor torque anywhere, including the ramp-in.
    let worst = rig
        .samples
        .windows(2)
        .map(|w| (w[1].bws.m_z - w[0].bws.m_z).abs())
        .fold(0.0, f64::max);
    assert!(worst < 0.05, "largest motor torque step {worst} Nm");
}

#[test]
fn the_first_unloaded_run_becomes_the_reference_for_loaded_runs() {
    let gait = || Limb3Trajectory::gait(4.0, 0.6, 8.0);
    let start = gait().setpoint(0.0).q;
    let run = |load: &str, reference: Option<rehab_console::scenario::limb3::ReferenceTorque>| {
        let device = limb(DisturbanceSpec::named(load, 0).unwrap(), start, None);
        let mut rig = Rig::new(device, EngineConfig::default());
        rig.send(EngineCommand::LoadTrajectory(Box::new(gait())));
        if let Some(r) = reference {
            rig.send(EngineCommand::LoadReference(Box::new(r)));
        }
        // Idle (holding) for a second first, as a session does.
        rig.run(1000, true);
        rig.request(Request::StartRun {
            joints: JointMask::ALL,
        });
        rig.run(10_000, true);
        rig
    };
    let unloaded = run("none", None);
    let reference = reference_torque(&unloaded.samples).unwrap();
    // Indexed by trajectory time, over the whole trajectory, one row per replay tick.
    assert!(reference.time_s.windows(2).all(|w| w[1] > w[0]));
    assert!(*reference.time_s.last().unwrap() > 7.9);
    let hip_ise = |rig: &Rig<SimLimb3Device>| {
        rig.samples
            .iter()
            .filter(|s| s.mode == ModeTag::Run)
            .map(|s| s.limb.e[0] * s.limb.e[0] * 1e-3)
            .sum::<f64>()
    };
    let loaded = run("500g", Some(reference.clone()));
    // The force loop tracks tau_R: the loaded samples carry it.
    assert!(loaded.samples.iter().any(|s| s.limb.tau_ref != [0.0; 3]));
    let (a, b) = (hip_ise(&unloaded), hip_ise(&loaded));
    assert!(
        b < 1.25 * a,
        "hip ISE unloaded {a}, with 500 g against the reference {b}"
    );
}

#[test]
fn bws_follows_a_recorded_pattern_and_a_share_of_body_weight() {
    // The healthy-gait pattern, recorded at 100 Hz over one 0.5 s cycle, looped.
    let times: Vec<f64> = (0..=50).map(|k| f64::from(k) * 0.01).collect();
    let xs: Vec<f64> = times
        .iter()
        .map(|t| PassivePattern::HealthyGait.setpoint(*t).x_m)
        .collect();
    let recorded = RecordedPattern::new(&times, &xs).unwrap();
    let sim = BwsSim::new(BwsSimConfig::default(), BwsState::default());
    let mut rig = Rig::new(SimBwsDevice::new(sim), EngineConfig::default());
    rig.send(EngineCommand::LoadBwsPattern(Box::new(recorded)));
    // 30 % of 70 kg.
    let options = BwsOptions::percent_body_weight(
        30.0,
        70.0,
        PassivePattern::Recorded,
        rehab_console::control::bws::BwsControllerKind::PdCompensated,
    );
    assert!((options.support_force_n - 206.01).abs() < 0.01);
    rig.send(EngineCommand::SetBwsOptions(options));
    rig.request(Request::StartBws);
    rig.run(5000, true);
    let last = last_second_of_bws(&rig.samples);
    // It moves like the pattern it recorded (amplitude 6 mm) and tracks it to micrometres.
    let swing = last.x_d_swing;
    assert!((swing - 0.012).abs() < 0.001, "{swing}");
    let worst = last.peak_passive_error;
    assert!(worst < 1e-4, "{worst}");
    let mean = last.mean_support_force;
    assert!((mean - 206.0).abs() < 5.0, "{mean}");
}

#[test]
fn a_board_fault_flag_stops_on_the_tick_it_is_raised_and_zero_offsets_come_from_the_profile() {
    let mut device = Faulty::new(limb(vec![], [0.3, -0.2, 0.1], None));
    device.fault_from = Some(400);
    let config = EngineConfig {
        zero_offsets_rad: [0.3, -0.2, 0.1],
        ..Default::default()
    };
    let mut rig = Rig::new(device, config);
    rig.run(600, true);
    // health() is asked after read 401 has been taken, i.e. on tick 400.
    let cause = StopCause::BoardFault { flags: 0x4 };
    assert_eq!(rig.stop_event(), Some((400, cause)));
    assert_eq!(
        cause.explain(),
        "the device's board reported a fault: over-temperature"
    );
    assert_eq!(
        StopCause::BoardFault { flags: 0x82 }.explain(),
        "the device's board reported a fault: its command watchdog expired and released the \
         drives, flags 0x0080"
    );
    // The profile's offsets apply from the first tick: the limb reads zero where it starts.
    assert!(
        rig.sample_at(0).limb.q.iter().all(|v| v.abs() < 1e-4),
        "{:?}",
        rig.sample_at(0).limb.q
    );
}

#[test]
fn a_bws_stop_holds_the_patient_where_it_happened() {
    let sim = BwsSim::new(BwsSimConfig::default(), BwsState::default());
    let mut config = EngineConfig::default();
    // A travel limit the healthy-gait pattern (6 mm) crosses once it has faded in.
    config.limits.bws_travel_max_m = 0.004;
    let mut rig = Rig::new(SimBwsDevice::new(sim), config);
    rig.send(EngineCommand::SetBwsOptions(BwsOptions {
        support_force_n: 200.0,
        pattern: PassivePattern::HealthyGait,
        ..Default::default()
    }));
    rig.request(Request::StartBws);
    rig.run(6000, true);
    let (tick, cause) = rig.stop_event().unwrap();
    assert!(matches!(cause, StopCause::BwsTravel { .. }), "{cause:?}");
    let at_stop = rig.sample_at(tick).bws.x;
    // The simulated load stays what it was when the unit stopped.
    let before: Vec<f64> = rig
        .samples
        .iter()
        .filter(|s| s.tick + 200 > tick && s.tick <= tick)
        .map(|s| s.bws.support_force)
        .collect();
    let force_at_stop = before.iter().sum::<f64>() / before.len() as f64;
    let later: Vec<&EngineSample> = rig.samples.iter().filter(|s| s.tick > tick + 500).collect();
    assert!(!later.is_empty());
    // Held: the chair stays near where it was, and the patient's weight stays on the rope.
    for s in later {
        assert!(
            (s.bws.x - at_stop).abs() < 0.002,
            "x {} vs {at_stop}",
            s.bws.x
        );
        assert!(
            (s.bws.support_force - force_at_stop).abs() < 20.0,
            "{} vs {force_at_stop}",
            s.bws.support_force
        );
    }
}

#[test]
fn bws_support_can_change_mid_session_but_its_pattern_cannot() {
    let sim = BwsSim::new(BwsSimConfig::default(), BwsState::default());
    let mut rig = Rig::new(SimBwsDevice::new(sim), EngineConfig::default());
    let options = BwsOptions {
        support_force_n: 150.0,
        pattern: PassivePattern::HealthyGait,
        ..Default::default()
    };
    rig.send(EngineCommand::SetBwsOptions(options));
    rig.request(Request::StartBws);
    rig.run(3000, true);
    rig.send(EngineCommand::SetBwsOptions(BwsOptions {
        support_force_n: 250.0,
        ..options
    }));
    rig.send(EngineCommand::SetBwsOptions(BwsOptions {
        pattern: PassivePattern::PatientGait,
        ..options
    }));
    rig.run(3000, true);
    assert!(rig.events.iter().any(|e| matches!(
        e,
        EngineEvent::Refused {
            reason: Refusal::NotIdle,
            ..
        }
    )));
    assert_eq!(rig.stop_event(), None);
    let last = last_second_of_bws(&rig.samples);
    let mean = last.mean_support_force;
    assert!((mean - 250.0).abs() < 5.0, "{mean}");
    // Still the healthy-gait amplitude (6 mm), not the patient's pattern.
    let swing = last.x_d_swing;
    assert!((swing - 0.012).abs() < 0.001, "{swing}");
}

/// Stopping or pausing the BWS unit mid-stride fades the pattern out instead of jumping to
/// a still set-point (a jump makes the law's `phi_d` leap and the motor torque trip the
/// supervisor); resuming fades it back in.
#[test]
fn bws_stop_and_pause_mid_stride_fade_the_pattern_without_a_jump() {
    let mut rig = bws_rig_started(200.0);
    rig.run(3100, true);
    rig.request(Request::Pause);
    rig.run(2500, true);
    assert!(matches!(rig.core.mode(), Mode::Paused { .. }));
    rig.request(Request::Resume);
    rig.run(3000, true);
    rig.request(Request::Stop);
    rig.run(3000, true);
    assert_eq!(rig.core.mode(), Mode::Idle, "{:?}", rig.events);
    assert_smooth_bws_setpoint(&rig.samples);
    // Still, after the fade-out: held at the middle, tracking within micrometres.
    let last = rig.samples.last().unwrap();
    assert_eq!(last.bws.x_d, 0.0);
    assert!(last.bws.e_p.abs() < 1e-5, "{}", last.bws.e_p);
}

/// Resuming while the pause's fade-out is still under way picks the pattern up at the weight
/// it had faded to, instead of restarting the fade-in from zero: a restart makes the
/// set-point jump by half a stride and the motor torque trip the supervisor.
#[test]
fn bws_resumed_mid_fade_out_continues_without_a_jump() {
    let mut rig = bws_rig_started(200.0);
    rig.run(3100, true);
    for pause_ticks in [300, 1000, 1700] {
        rig.request(Request::Pause);
        rig.run(pause_ticks, true);
        rig.request(Request::Resume);
        rig.run(1500, true);
        assert_eq!(
            rig.core.mode(),
            Mode::Bws,
            "after a {pause_ticks}-tick pause: {:?}",
            rig.events
        );
    }
    assert_smooth_bws_setpoint(&rig.samples);
}
