//! The BWS unit against independent references: a fine-step RK4 integration of eq. (1)
//! against the simulator's exact zero-order-hold step, the static equilibrium, the Lyapunov function of eq. (13)
//! along closed-loop runs, the seed's micrometre passive errors, and the rate at which the
//! sampled law stops diverging.

// Tests may panic: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rehab_console::control::bws::BwsControllerKind;
use rehab_console::device::sim::bws::{BwsSim, BwsSimConfig};
use rehab_console::device::sim::integrator::rk4_step;
use rehab_console::model::bws::{BwsParams, BwsState};
use rehab_console::scenario::bws::{run_bws, BwsSample, BwsScenario};

#[test]
fn exact_step_matches_an_independent_fine_rk4_integration() {
    let p = BwsParams::default();
    let f = 300.0;
    let dt = 5e-5;
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut sim = BwsSim::new(BwsSimConfig::default(), BwsState::default());
    let mut y = [0.0; 4];
    let mut worst: f64 = 0.0;
    let mut torque = 0.0;
    for k in 0..20_000 {
        // A new torque every 1 ms, held over ten RK4 steps of 5 us per control period.
        if k % 20 == 0 {
            torque = rng.gen_range(-1.0..0.2);
        }
        for i in 0..10 {
            y = rk4_step(f64::from(i) * dt / 10.0, &y, dt / 10.0, |_, y| {
                let s = BwsState {
                    phi_rad: y[0],
                    phi_rad_per_s: y[1],
                    x_m: y[2],
                    x_m_per_s: y[3],
                };
                let (phi_dd, x_dd) = p.accelerations(&s, torque, f);
                [y[1], phi_dd, y[3], x_dd]
            });
        }
        sim.step(torque, f, dt);
        let s = sim.state();
        let scale = [8.0, 200.0, 0.01, 0.5];
        for (i, v) in [s.phi_rad, s.phi_rad_per_s, s.x_m, s.x_m_per_s]
            .iter()
            .enumerate()
        {
            worst = worst.max((v - y[i]).abs() / scale[i]);
        }
    }
    assert!(worst < 1e-10, "worst scaled difference {worst}");
    // The state really moved: the test is not comparing two rests.
    assert!(sim.state().phi_rad.abs() > 1.0, "{:?}", sim.state());
}

#[test]
fn static_equilibrium_holds_phi_at_minus_2f_over_ks_c() {
    let p = BwsParams::default();
    for f in [100.0, 300.0] {
        let start = BwsState {
            phi_rad: p.static_motor_angle(f),
            ..Default::default()
        };
        assert!(
            (start.phi_rad - (-2.0 * f / (p.spring_stiffness_n_per_m * p.screw_ratio()))).abs()
                < 1e-12
        );
        let mut sim = BwsSim::new(BwsSimConfig::default(), start);
        for _ in 0..20_000 {
            sim.step(p.static_motor_torque(f), f, 5e-5);
        }
        let s = sim.state();
        assert!(
            (s.phi_rad - start.phi_rad).abs() < 1e-9 && s.x_m.abs() < 1e-12,
            "{s:?}"
        );
        assert!((sim.sense().support_force_n - f).abs() < 1e-6);
    }
}

fn samples(
    variant: u8,
    kind: BwsControllerKind,
    rate_hz: f64,
    duration_s: f64,
) -> (Vec<BwsSample>, rehab_console::scenario::bws::BwsSummary) {
    let mut s = BwsScenario::variant(variant, kind).unwrap();
    s.control_rate_hz = rate_hz;
    s.duration_s = duration_s;
    let mut out = Vec::new();
    let summary = run_bws(&s, 1, |x| out.push(*x));
    (out, summary)
}

#[test]
fn lyapunov_function_decreases_along_closed_loop_runs() {
    for variant in 1..=3 {
        let (run, summary) = samples(variant, BwsControllerKind::PdCompensated, 20_000.0, 2.0);
        assert!(!summary.diverged);
        let l: Vec<f64> = run.iter().map(|s| s.bws.lyapunov).collect();
        // Below this the errors are at floating-point level and L only jitters.
        let floor = 1e-9 * l[0];
        let above: Vec<f64> = l.iter().copied().take_while(|v| *v > floor).collect();
        let increases = above.windows(2).filter(|w| w[1] > w[0]).count();
        assert!(
            above.len() > 100,
            "variant {variant}: L fell to its floor at once"
        );
        assert!(
            increases * 1000 < above.len(),
            "variant {variant}: L rose in {increases} of {} steps",
            above.len()
        );
        // Window maxima fall, window after window (0.1 s windows), until the floor.
        let maxima: Vec<f64> = l
            .chunks(2000)
            .map(|c| c.iter().cloned().fold(0.0, f64::max))
            .take_while(|m| *m > floor)
            .collect();
        for w in maxima.windows(2) {
            assert!(w[1] < w[0], "variant {variant}: {maxima:?}");
        }
        assert!(
            l[l.len() - 1] < 1e-4 * l[0],
            "variant {variant}: {} vs {}",
            l[l.len() - 1],
            l[0]
        );
    }
}

#[test]
fn passive_error_after_half_a_second_is_micrometres() {
    // models.md: order 1e-8 m for variant 1, a few micrometres for variants 2 and 3.
    let bounds = [(1u8, 1e-7), (2, 1e-5), (3, 1e-5)];
    for (variant, bound) in bounds {
        let (_, s) = samples(variant, BwsControllerKind::PdCompensated, 20_000.0, 3.0);
        assert!(
            s.passive_peak_error_after_0_5_s_m < bound,
            "variant {variant}: {}",
            s.passive_peak_error_after_0_5_s_m
        );
        assert!(s.passive_peak_error_after_0_5_s_m > 0.0);
    }
}

#[test]
fn pd_plus_compensation_beats_plain_pd_by_orders_of_magnitude() {
    for variant in 1..=3 {
        let (_, pdc) = samples(variant, BwsControllerKind::PdCompensated, 20_000.0, 3.0);
        let (_, pd) = samples(variant, BwsControllerKind::Pd, 20_000.0, 3.0);
        assert!(!pd.diverged);
        assert!(
            pd.passive_peak_error_after_0_5_s_m > 30.0 * pdc.passive_peak_error_after_0_5_s_m,
            "variant {variant}: pd {} pdc {}",
            pd.passive_peak_error_after_0_5_s_m,
            pdc.passive_peak_error_after_0_5_s_m
        );
    }
}

#[test]
fn one_kilohertz_zero_order_hold_diverges_and_twenty_kilohertz_does_not() {
    let (_, slow) = samples(2, BwsControllerKind::PdCompensated, 1_000.0, 1.0);
    assert!(slow.diverged, "{slow:?}");
    assert!(slow.diverged_at_s.unwrap() < 0.1);
    let (_, fast) = samples(2, BwsControllerKind::PdCompensated, 20_000.0, 1.0);
    assert!(!fast.diverged);
    assert!(fast.passive_peak_error_after_0_5_s_m < 1e-5);
}

#[test]
fn the_same_inputs_give_bit_identical_outputs() {
    let run = || {
        let mut s = BwsScenario::variant(3, BwsControllerKind::PdCompensated).unwrap();
        s.sim = BwsSimConfig::mismatched();
        s.duration_s = 0.3;
        let mut out = Vec::new();
        run_bws(&s, 7, |x| out.push(x.csv_record().map(f64::to_bits)));
        out
    };
    let (a, b) = (run(), run());
    assert_eq!(a, b);
    let mut s = BwsScenario::variant(3, BwsControllerKind::PdCompensated).unwrap();
    s.sim = BwsSimConfig {
        seed: 2,
        ..BwsSimConfig::mismatched()
    };
    s.duration_s = 0.3;
    let mut other = Vec::new();
    run_bws(&s, 7, |x| other.push(x.csv_record().map(f64::to_bits)));
    assert_ne!(a, other, "a different noise seed must change the run");
}

#[test]
fn cli_writes_the_documented_csv_header_and_a_summary() {
    let bin = env!("CARGO_BIN_EXE_rehab-console");
    let out = std::process::Command::new(bin)
        .args(["simulate", "bws", "--variant", "2", "--duration", "0.2"])
        .output()
        .unwrap();
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    let mut lines = text.lines();
    assert_eq!(
        lines.next(),
        Some("t,x_d,x,phi_d,phi,e_p,e_a,m_z,m_z_pd,m_z_comp,support_force,lyapunov")
    );
    assert_eq!(lines.count(), 200);
    let out = std::process::Command::new(bin)
        .args([
            "simulate",
            "bws",
            "--variant",
            "1",
            "--duration",
            "0.01",
            "--extended",
        ])
        .output()
        .unwrap();
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text
        .lines()
        .next()
        .unwrap()
        .ends_with(",lyapunov,s_a,s_p,lyapunov_rate"));
    let out = std::process::Command::new(bin)
        .args([
            "simulate",
            "bws",
            "--variant",
            "3",
            "--controller",
            "pd",
            "--summary",
            "--duration",
            "1",
        ])
        .output()
        .unwrap();
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["controller"], "pd");
    assert_eq!(v["support_force_n"], 300.0);
    for bad in [
        vec!["--variant", "4"],
        vec!["--variant", "1", "--controller", "pid"],
        vec!["--variant", "1", "--duration", "-1"],
    ] {
        let out = std::process::Command::new(bin)
            .args(["simulate", "bws"])
            .args(&bad)
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "{bad:?}");
        assert!(!String::from_utf8_lossy(&out.stderr).contains("panicked"));
    }
}
