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
use rehab_console::engine::core::{
    BwsOptions, EngineCommand, EngineConfig, EngineCore, EngineEvent, EngineSample, ModeTag,
};
use rehab_console::engine::mode::Request;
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
    let p = BwsParams::default();
    let dt = 1e-3;
    let start = BwsState {
        phi_rad: p.static_motor_angle(support_force_n),
        ..Default::default()
    };
    let mut plant = BwsSim::new(BwsSimConfig::default(), start);
    let mut servo = SpeedServo::new(SpeedServoConfig::default(), p.inertia_kgm2);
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

/// A cascade that does not track: diverged, or off by more than half the pattern's swing.
fn fails(error: Option<f64>) -> bool {
    error.is_none_or(|e| e > 0.01)
}

#[test]
fn table_2_gains_fail_in_the_1_khz_cascade_and_the_speed_mode_gains_track() {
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
    // The speed-mode gains hold with up to three ticks of link latency (a serial board's
    // reading is up to a tick old, its command up to a tick late, and one tick spare).
    // Measured: 0.11-0.16 mm unloaded, 0.42-0.43 mm at 300 N, of eq. (20)'s 22 mm swing.
    for latency in 0..=3 {
        for (force, bound) in [(0.0, 2e-4), (300.0, 5e-4)] {
            let worst = cascade_error(BwsGains::speed_mode(), force, latency, 4.0)
                .unwrap_or_else(|| panic!("speed-mode gains, {force} N, {latency} late: diverged"));
            assert!(
                worst < bound,
                "speed-mode gains, {force} N, {latency} ticks late: passive error {worst} m"
            );
        }
    }
    // The limit is the loop's, not lambda_p's alone: lambda_a = 120 on top of the plant's own
    // k_s / b_s = 323 1/s in eq. (10) still tracks at two ticks but fails at three.
    let fast_active = BwsGains {
        lambda_a: 120.0,
        ..BwsGains::speed_mode()
    };
    assert!(!fails(cascade_error(fast_active, 0.0, 2, 3.0)));
    assert!(fails(cascade_error(fast_active, 0.0, 3, 3.0)));
}

fn engine_bws(support_force_n: f64, pattern: PassivePattern, ticks: u64) -> Vec<EngineSample> {
    let p = BwsParams::default();
    let plant = BwsSim::new(BwsSimConfig::default(), BwsState::default());
    let servo = SpeedServo::new(SpeedServoConfig::default(), p.inertia_kgm2);
    let (mut core, mut q) = EngineCore::new(
        SimBwsDevice::with_speed_servo(plant, servo),
        EngineConfig::default(),
    );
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
    let mut samples = Vec::new();
    for k in 0..ticks {
        if k % 100 == 0 {
            q.commands.push(EngineCommand::Heartbeat).unwrap();
        }
        core.tick();
        while let Ok(s) = q.samples.pop() {
            samples.push(s);
        }
        while let Ok(e) = q.events.pop() {
            assert!(
                !matches!(e, EngineEvent::ProtectiveStop { .. }),
                "{e:?} at tick {k}"
            );
        }
    }
    samples
}

#[test]
fn the_engine_runs_a_speed_mode_unit_at_one_law_step_a_tick() {
    for (force, pattern) in [
        (0.0, PassivePattern::PatientGait),
        (300.0, PassivePattern::PatientGait),
        (300.0, PassivePattern::HealthyGait),
    ] {
        let samples = engine_bws(force, pattern, 6000);
        assert!(samples.iter().all(|s| s.mode == ModeTag::Bws));
        // After the 2 s fade-in and the force ramp, the chair follows the pattern.
        let late: Vec<_> = samples.iter().skip(3500).collect();
        let worst = late.iter().map(|s| s.bws.e_p.abs()).fold(0.0, f64::max);
        let swing = late.iter().map(|s| s.bws.x_d).fold(f64::MIN, f64::max)
            - late.iter().map(|s| s.bws.x_d).fold(f64::MAX, f64::min);
        assert!(swing > 0.01, "{pattern:?}: pattern swing {swing} m");
        assert!(
            worst < 0.04 * swing,
            "{pattern:?} at {force} N: passive error {worst} m of a {swing} m swing"
        );
        // The rope carries the support; no torque leaves the PC (the drive makes it).
        let mean_force = late.iter().map(|s| s.bws.support_force).sum::<f64>() / late.len() as f64;
        assert!((mean_force - force).abs() < 5.0, "{mean_force} N");
        assert!(late.iter().all(|s| s.bws.m_z == 0.0 && s.bws.m_z_pd == 0.0));
    }
}
