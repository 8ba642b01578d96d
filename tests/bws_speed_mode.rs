//! The BWS unit the way its hardware runs it: the law at the engine's 1 kHz sending a set
//! speed to a servo drive in speed mode (`SpeedServo`, the drive's own 20 kHz loop). Why the
//! cascade has its own gains, and what it achieves, through the plain loop and through the
//! engine.

// Tests may panic: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::collections::VecDeque;

use rehab_console::control::bws::{BwsController, BwsControllerKind, BwsGains};
use rehab_console::control::trajectory::PassivePattern;
use rehab_console::device::sim::bws::{BwsSim, BwsSimConfig};
use rehab_console::device::sim::device::SimBwsDevice;
use rehab_console::device::sim::servo::{SpeedServo, SpeedServoConfig};
use rehab_console::device::{Actuation, BwsDrive, Device, DeviceError, DeviceKind, Reading};
use rehab_console::engine::core::{
    BwsOptions, EngineCommand, EngineConfig, EngineCore, EngineEvent, EngineSample, ModeTag,
};
use rehab_console::engine::mode::Request;
use rehab_console::engine::supervisor::StopCause;
use rehab_console::model::bws::{BwsParams, BwsState};

/// Worst passive error after `settle_s` of eq. (20) at `support_force_n`, the set speed
/// reaching the drive `latency_ticks` engine ticks after the reading it was computed from;
/// `None` if the chair leaves +-0.1 m (diverged).
fn cascade_error(
    gains: BwsGains,
    support_force_n: f64,
    latency_ticks: usize,
    seconds: f64,
) -> Option<f64> {
    cascade_error_with(
        SpeedServoConfig::default(),
        gains,
        support_force_n,
        latency_ticks,
        seconds,
    )
}

fn cascade_error_with(
    drive: SpeedServoConfig,
    gains: BwsGains,
    support_force_n: f64,
    latency_ticks: usize,
    seconds: f64,
) -> Option<f64> {
    let p = BwsParams::default();
    let dt = 1e-3;
    let start = BwsState {
        phi_rad: p.static_motor_angle(support_force_n),
        ..Default::default()
    };
    let mut plant = BwsSim::new(BwsSimConfig::default(), start);
    let mut servo = SpeedServo::new(drive, p.inertia_kgm2);
    let mut law = BwsController::new(BwsControllerKind::PdCompensated, gains, p);
    law.reset(start.phi_rad);
    let mut in_flight: VecDeque<f64> = std::iter::repeat_n(0.0, latency_ticks).collect();
    // Let the drive take up the static load before the pattern starts.
    for _ in 0..200 {
        servo.drive(&mut plant, Some(0.0), support_force_n, dt);
    }
    let mut worst: f64 = 0.0;
    for k in 0..(seconds / dt) as usize {
        let t = k as f64 * dt;
        // A one-second quintic fade-in, as the engine's.
        let s = (t / 1.0).min(1.0);
        let w = s * s * s * (10.0 - 15.0 * s + 6.0 * s * s);
        let mut sp = PassivePattern::PatientGait.setpoint(t);
        sp.x_m *= w;
        sp.v_m_per_s *= w;
        sp.a_m_per_s2 *= w;
        sp.jerk_m_per_s3 *= w;
        let state = plant.state();
        let out = law.step(&state, &sp, support_force_n, dt);
        in_flight.push_back(law.set_speed(&out));
        let applied = in_flight.pop_front().unwrap();
        servo.drive(&mut plant, Some(applied), support_force_n, dt);
        let x = plant.state().x_m;
        if !x.is_finite() || x.abs() > 0.1 {
            return None;
        }
        if t > 1.5 {
            worst = worst.max((sp.x_m - x).abs());
        }
    }
    Some(worst)
}

/// A cascade that does not track: diverged, or off by more than 2 mm (a fourteenth of eq.
/// (20)'s swing; the working ones stay under 0.5 mm).
fn fails(error: Option<f64>) -> bool {
    error.is_none_or(|e| e > 2e-3)
}

/// The gains the hardware defaults to, and the softer set for a slower drive or link.
const SOFT: BwsGains = BwsGains {
    lambda_a: 30.0,
    lambda_p: 30.0,
    k_a: 3.0,
    k_p: 120.0,
};

fn drive(bandwidth_rad_per_s: f64) -> SpeedServoConfig {
    SpeedServoConfig {
        bandwidth_rad_per_s,
        ..Default::default()
    }
}

/// Asserts `gains` track eq. (20) to `bound` with up to `max_latency` ticks, loaded or not,
/// on a drive of `bandwidth`, and fail one tick later.
fn assert_latency_limit(gains: BwsGains, bandwidth: f64, max_latency: usize, bound: f64) {
    for force in [0.0, 300.0] {
        for latency in 0..=max_latency {
            let e = cascade_error_with(drive(bandwidth), gains, force, latency, 4.0);
            assert!(
                e.is_some_and(|e| e < bound),
                "{gains:?}, {bandwidth} rad/s drive, {force} N, {latency} ticks late: {e:?}"
            );
        }
        let e = cascade_error_with(drive(bandwidth), gains, force, max_latency + 1, 4.0);
        assert!(
            fails(e),
            "{gains:?}, {bandwidth} rad/s drive, {force} N, {} ticks late: tracked to {e:?}",
            max_latency + 1
        );
    }
}

#[test]
fn table_2_gains_fail_in_the_1_khz_cascade() {
    // Table 2 was chosen for the torque law at >= 20 kHz; held over 1 ms as a set speed it
    // does not track at any latency, loaded or not.
    for latency in 0..=3 {
        for force in [0.0, 300.0] {
            let error = cascade_error(BwsGains::default(), force, latency, 3.0);
            assert!(
                fails(error),
                "Table 2, {force} N, {latency} ticks late: tracked to {error:?} m"
            );
        }
    }
}

#[test]
fn the_speed_mode_gains_track_with_up_to_two_ticks_of_latency() {
    // A serial board's reading is up to a tick old when the engine reads it, and the command
    // up to a tick late at the drive. Measured: 0.15 mm of eq. (20)'s 28 mm swing.
    assert_latency_limit(BwsGains::speed_mode(), 3000.0, 2, 2e-4);
    // The drive's speed loop is inside the cascade: a slower one leaves less room.
    assert_latency_limit(BwsGains::speed_mode(), 1000.0, 1, 2e-4);
}

#[test]
fn softer_gains_buy_latency_with_stiffness() {
    // Measured: 0.11-0.16 mm unloaded, 0.42-0.43 mm at 300 N.
    assert_latency_limit(SOFT, 3000.0, 3, 5e-4);
    assert_latency_limit(SOFT, 1000.0, 2, 5e-4);
}

/// The chair's settled position, holding `x_d = 0`, when the patient's weight on the harness
/// steps from the `assumed_n` the law assumes to `load_n` (a patient leaning on the harness,
/// or slumping into it).
fn settled_chair_position(gains: BwsGains, assumed_n: f64, load_n: f64) -> f64 {
    let p = BwsParams::default();
    let dt = 1e-3;
    let start = BwsState {
        phi_rad: p.static_motor_angle(assumed_n),
        ..Default::default()
    };
    let mut plant = BwsSim::new(BwsSimConfig::default(), start);
    let mut servo = SpeedServo::new(SpeedServoConfig::default(), p.inertia_kgm2);
    let mut law = BwsController::new(BwsControllerKind::PdCompensated, gains, p);
    law.reset(start.phi_rad);
    let hold = PassivePattern::Hold.setpoint(0.0);
    let mut in_flight = 0.0;
    let mut sum = 0.0;
    let steps = 6000;
    for k in 0..steps {
        let out = law.step(&plant.state(), &hold, assumed_n, dt);
        let command = std::mem::replace(&mut in_flight, law.set_speed(&out));
        servo.drive(&mut plant, Some(command), load_n, dt);
        if k >= steps - 1000 {
            sum += plant.state().x_m;
        }
    }
    sum / 1000.0
}

#[test]
fn a_load_the_law_does_not_know_moves_the_chair_by_2_df_over_kp_lambda_p() {
    // Eq. (10) at rest: k_p lambda_p e_p + k_s x - k_s c phi - 2F = 0, and the plant's second
    // row at rest gives k_s x - k_s c phi = 2 F_true; so x = 2 (F_true - F) / (k_p lambda_p).
    // The cascade's stiffness against a patient leaning on the harness is k_p lambda_p /  2.
    for gains in [BwsGains::speed_mode(), SOFT] {
        for (assumed, load) in [(0.0, 50.0), (150.0, 100.0), (300.0, 330.0)] {
            let x = settled_chair_position(gains, assumed, load);
            let expected = 2.0 * (load - assumed) / (gains.k_p * gains.lambda_p);
            assert!(
                (x - expected).abs() < 0.02 * expected.abs(),
                "{gains:?}: {load} N on a law assuming {assumed} N: chair at {x} m, expected {expected} m"
            );
        }
    }
}

/// A BWS session through the engine on the simulated unit behind `drive`: its samples and
/// its first protective stop.
fn engine_bws(
    drive: SpeedServoConfig,
    support_force_n: f64,
    pattern: PassivePattern,
    ticks: u64,
) -> (Vec<EngineSample>, Option<(u64, StopCause)>) {
    engine_bws_on(speed_mode_unit(drive), support_force_n, pattern, ticks)
}

fn speed_mode_unit(drive: SpeedServoConfig) -> SimBwsDevice {
    let p = BwsParams::default();
    let plant = BwsSim::new(BwsSimConfig::default(), BwsState::default());
    SimBwsDevice::with_speed_servo(plant, SpeedServo::new(drive, p.inertia_kgm2))
}

fn engine_bws_on<D: Device>(
    device: D,
    support_force_n: f64,
    pattern: PassivePattern,
    ticks: u64,
) -> (Vec<EngineSample>, Option<(u64, StopCause)>) {
    let (mut core, mut q) = EngineCore::new(device, EngineConfig::default());
    q.commands
        .push(EngineCommand::SetBwsOptions(BwsOptions {
            support_force_n,
            pattern,
            controller: BwsControllerKind::PdCompensated,
        }))
        .unwrap();
    q.commands
        .push(EngineCommand::Request(Request::StartBws))
        .unwrap();
    let (mut samples, mut stop) = (Vec::new(), None);
    for k in 0..ticks {
        if k % 100 == 0 {
            q.commands.push(EngineCommand::Heartbeat).unwrap();
        }
        core.tick();
        while let Ok(s) = q.samples.pop() {
            samples.push(s);
        }
        while let Ok(e) = q.events.pop() {
            if let EngineEvent::ProtectiveStop { tick, cause } = e {
                stop.get_or_insert((tick, cause));
            }
        }
    }
    (samples, stop)
}

#[test]
fn the_engine_runs_a_speed_mode_unit_at_one_law_step_a_tick() {
    for (force, pattern) in [
        (0.0, PassivePattern::PatientGait),
        (300.0, PassivePattern::PatientGait),
        (300.0, PassivePattern::HealthyGait),
    ] {
        let (samples, stop) = engine_bws(SpeedServoConfig::default(), force, pattern, 6000);
        assert_eq!(stop, None);
        assert!(samples.iter().all(|s| s.mode == ModeTag::Bws));
        // After the 2 s fade-in and the force ramp, the chair follows the pattern.
        let late: Vec<_> = samples.iter().skip(3500).collect();
        let worst = late.iter().map(|s| s.bws.e_p.abs()).fold(0.0, f64::max);
        let swing = late.iter().map(|s| s.bws.x_d).fold(f64::MIN, f64::max)
            - late.iter().map(|s| s.bws.x_d).fold(f64::MAX, f64::min);
        eprintln!(
            "{pattern:?} at {force} N: worst passive error {worst:.2e} m of a {swing:.3} m swing"
        );
        assert!(swing > 0.01, "{pattern:?}: pattern swing {swing} m");
        // Measured 40 um unloaded, 11 um at 300 N (the torque law at 20 kHz: micrometres).
        assert!(
            worst < 1e-4,
            "{pattern:?} at {force} N: passive error {worst} m of a {swing} m swing"
        );
        // The rope carries the support; no torque leaves the PC (the drive makes it).
        let mean_force = late.iter().map(|s| s.bws.support_force).sum::<f64>() / late.len() as f64;
        assert!((mean_force - force).abs() < 5.0, "{mean_force} N");
        assert!(late.iter().all(|s| s.bws.m_z == 0.0 && s.bws.m_z_pd == 0.0));
    }
}

#[test]
fn a_drive_that_cannot_follow_is_stopped_for_its_following_error() {
    // A drive whose peak torque (0.3 N m) is below what 300 N of support needs at the screw
    // (2 F c = 0.48 N m): it falls behind its set speed as the support ramps in.
    let weak = SpeedServoConfig {
        torque_limit_nm: 0.3,
        ..Default::default()
    };
    let (samples, stop) = engine_bws(weak, 300.0, PassivePattern::HealthyGait, 5000);
    let (tick, cause) = stop.expect("no protective stop");
    assert!(
        matches!(cause, StopCause::BwsFollowingError { error_rad } if error_rad.abs() > 5.0),
        "{cause:?} at tick {tick}"
    );
    // Caught while the chair is still well inside its travel.
    let at_stop = samples.iter().find(|s| s.tick == tick).unwrap();
    assert!(at_stop.bws.x.abs() < 0.025, "chair at {} m", at_stop.bws.x);
    eprintln!(
        "stopped at tick {tick}, chair at {:.2} mm",
        at_stop.bws.x * 1e3
    );
}

/// The speed-mode unit behind an engine that stalls once: after its `stall_after`-th command
/// the drive holds that set speed for `stall_ms` more milliseconds before the engine runs
/// again, as a board's drive does while the PC's thread is descheduled.
struct StalledEngine {
    unit: SimBwsDevice,
    stall_after: u64,
    stall_ms: u32,
    commands: u64,
}

impl Device for StalledEngine {
    fn kind(&self) -> DeviceKind {
        self.unit.kind()
    }

    fn bws_drive(&self) -> BwsDrive {
        self.unit.bws_drive()
    }

    fn read(&mut self) -> Result<Reading, DeviceError> {
        self.unit.read()
    }

    fn write(&mut self, actuation: &Actuation, dt: f64) -> Result<(), DeviceError> {
        self.unit.write(actuation, dt)?;
        self.commands += 1;
        if self.commands == self.stall_after {
            for _ in 0..self.stall_ms {
                self.unit.write(actuation, 1e-3)?;
            }
        }
        Ok(())
    }
}

#[test]
fn a_stalled_engine_finds_the_set_point_where_the_drive_has_carried_the_unit() {
    // While the engine is descheduled the board's drive goes on at the last set speed. The
    // pattern and eq. (12) must go on with it, on the board's clock; a set-point that waited
    // for the engine leaves the motor ahead by the set speed times the stall (measured with
    // the set-point on the engine's clock: 10 ms stalls stopped 4 of these 20 sessions for
    // their following error, 40 ms stalls 17). Stalls at 20 phases of the 0.7 Hz gait,
    // after the fade-in and the force ramp, at 300 N of support.
    let (baseline, _) = engine_bws(
        SpeedServoConfig::default(),
        300.0,
        PassivePattern::PatientGait,
        6000,
    );
    for (stall_ms, worst_motor_rad, worst_passive_m) in [
        (5, 0.05, 2e-5),
        (10, 0.2, 5e-5),
        (20, 1.5, 1.5e-4),
        (25, 3.0, 2.5e-4),
    ] {
        let (mut e_a, mut e_p) = (0.0_f64, 0.0_f64);
        for k in 0..20 {
            let stall_after = 4000 + k * 72;
            let stalled = StalledEngine {
                unit: speed_mode_unit(SpeedServoConfig::default()),
                stall_after,
                stall_ms,
                commands: 0,
            };
            let (samples, stop) = engine_bws_on(stalled, 300.0, PassivePattern::PatientGait, 6000);
            assert_eq!(
                stop, None,
                "{stall_ms} ms stall after command {stall_after}"
            );
            // The pattern's clock jumped with the board's: right after the stall the
            // set-point is where an unstalled session's is `stall_ms` ticks later.
            let sa = stall_after as usize;
            let unstalled = baseline[sa + stall_ms as usize].bws.x_d;
            assert!(
                (samples[sa].bws.x_d - unstalled).abs() < 1e-9,
                "{stall_ms} ms stall: set-point {} m, unstalled {unstalled} m",
                samples[sa].bws.x_d
            );
            let after = &samples[sa..];
            e_a = e_a.max(after.iter().map(|s| s.bws.e_a.abs()).fold(0.0, f64::max));
            e_p = e_p.max(after.iter().map(|s| s.bws.e_p.abs()).fold(0.0, f64::max));
        }
        eprintln!(
            "{stall_ms} ms stalls: worst motor error {e_a:.3} rad, passive error {e_p:.2e} m"
        );
        assert!(
            e_a < worst_motor_rad,
            "{stall_ms} ms stalls: motor error {e_a} rad"
        );
        assert!(
            e_p < worst_passive_m,
            "{stall_ms} ms stalls: passive error {e_p} m"
        );
    }
}
