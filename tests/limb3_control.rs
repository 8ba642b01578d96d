//! Closed-loop behaviour of the limb robot on the simulator: the seed's claim (PFFC keeps the
//! ISE flat under loads where PID and PD+G degrade), the simulator's sensors and
//! disturbances, determinism, and the CLI's Run-mode procedure.

// Tests may panic: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use rehab_console::control::limb3::{Limb3ControllerConfig, PdGravityGains};
use rehab_console::control::trajectory::{Limb3Trajectory, TrajectoryTable};
use rehab_console::device::sim::disturbance::DisturbanceSpec;
use rehab_console::device::sim::limb3::{Limb3Sim, Limb3SimConfig};
use rehab_console::model::friction::JointFriction;
use rehab_console::model::STANDARD_GRAVITY;
use rehab_console::scenario::experiments::{limb3_controllers, limb3_load_series, limb3_run};
use rehab_console::scenario::files;
use rehab_console::scenario::limb3::{run_limb3, Limb3Scenario};

#[test]
fn pffc_keeps_hip_ise_flat_under_2_and_5_newton_and_beats_both_baselines() {
    let [pffc, pid, pdg] = limb3_controllers().map(|c| limb3_load_series(c).unwrap());
    let hip = |series: &[(&str, rehab_console::scenario::limb3::Limb3Summary)], load: &str| {
        series
            .iter()
            .find(|(l, _)| *l == load)
            .map(|(_, s)| s.metrics.ise_rad2_s[0])
            .unwrap()
    };
    let unloaded = hip(&pffc, "none");
    for load in ["200g", "500g"] {
        let p = hip(&pffc, load);
        assert!(
            p < 1.25 * unloaded,
            "{load}: PFFC {p} vs unloaded {unloaded}"
        );
        assert!(
            p < hip(&pid, load),
            "{load}: PFFC {p} vs PID {}",
            hip(&pid, load)
        );
        assert!(
            p < hip(&pdg, load),
            "{load}: PFFC {p} vs PD+G {}",
            hip(&pdg, load)
        );
    }
    // The baselines do degrade: the comparison is not between three flat lines.
    assert!(hip(&pdg, "500g") > 2.0 * hip(&pdg, "none"));
    assert!(hip(&pid, "500g") > 1.2 * hip(&pid, "none"));
    // And the torque stays near the reference, as the seed's Figure 8 shows (0.3 Nm there).
    let te = pffc
        .iter()
        .find(|(l, _)| *l == "500g")
        .and_then(|(_, s)| s.metrics.peak_torque_error_nm)
        .unwrap();
    let te_pdg = pdg
        .iter()
        .find(|(l, _)| *l == "500g")
        .and_then(|(_, s)| s.metrics.peak_torque_error_nm)
        .unwrap();
    assert!(te[0] < 0.5 * te_pdg[0], "PFFC {te:?} vs PD+G {te_pdg:?}");
}

fn bits(scenario: &Limb3Scenario) -> Vec<[u64; 6]> {
    let mut out = Vec::new();
    run_limb3(scenario, |s| {
        out.push([
            s.limb.q[0].to_bits(),
            s.limb.q[1].to_bits(),
            s.limb.q[2].to_bits(),
            s.limb.tau[0].to_bits(),
            s.limb.tau_h[0].to_bits(),
            s.limb.tau_h[2].to_bits(),
        ])
    })
    .unwrap();
    out
}

#[test]
fn the_same_inputs_give_bit_identical_outputs() {
    let mut s = limb3_run(limb3_controllers()[0], "push", None).unwrap();
    s.duration_s = 3.0;
    assert_eq!(bits(&s), bits(&s));
    let mut other = s.clone();
    other.sim.seed = 99;
    assert_ne!(bits(&s), bits(&other));
}

#[test]
fn adaptive_substeps_agree_with_sixteen_fixed_to_a_tenth_of_a_count() {
    // Quantisation and noise off: with them, a one-count flip makes two runs part ways
    // for reasons that have nothing to do with the integrator.
    let run = |substeps: Option<u32>| {
        let mut s = limb3_run(limb3_controllers()[2], "500g", None).unwrap();
        s.duration_s = 10.0;
        if let Some(n) = substeps {
            s.sim.substeps = n;
            s.sim.substeps_moving = n;
        }
        s.sim.load_cell_noise_n = [0.0; 3];
        s.sim.encoder_counts_per_rev = [1e15; 3];
        let mut q = Vec::new();
        run_limb3(&s, |x| q.push(x.limb.q)).unwrap();
        q
    };
    let (coarse, fine) = (run(None), run(Some(16)));
    let resolution = std::f64::consts::TAU / 160_000.0;
    let worst = coarse
        .iter()
        .zip(&fine)
        .flat_map(|(a, b)| (0..3).map(move |j| (a[j] - b[j]).abs()))
        .fold(0.0, f64::max);
    assert!(worst <= 0.1 * resolution, "{worst} rad");
}

fn free_sim(friction: [JointFriction; 3]) -> Limb3Sim {
    let mut config = Limb3SimConfig {
        load_cell_noise_n: [0.0; 3],
        ..Default::default()
    };
    config.plant.gravity_mps2 = [0.0, 0.0];
    config.plant.friction = friction;
    Limb3Sim::new(config, None, [0.0; 3], [0.0; 3]).unwrap()
}

#[test]
fn static_friction_holds_below_breakaway_and_slips_above() {
    let friction = JointFriction::new(0.3, 0.2, 0.05);
    let mut held = free_sim([friction; 3]);
    let mut slipping = free_sim([friction; 3]);
    for _ in 0..2000 {
        held.step([0.2, 0.0, 0.0], 1e-3);
        slipping.step([0.45, 0.0, 0.0], 1e-3);
    }
    // Below T_m the joint only creeps, at about v_eps r / sqrt(1 - r^2) with r = tau / T_m.
    let creep = held.state().1[0];
    let r = 0.2f64 / 0.3;
    let bound = friction.regularisation_rad_per_s * r / (1.0 - r * r).sqrt() * 1.5;
    assert!(
        creep > 0.0 && creep < bound,
        "creep {creep} rad/s, bound {bound}"
    );
    // Above it, the joint accelerates away; once moving, Coulomb plus viscous (eq. 17)
    // balances the torque at (0.45 - 0.2) / 0.05 = 5 rad/s.
    let speed = slipping.state().1[0];
    assert!(speed > 1.0, "{speed}");
}

#[test]
fn sensors_quantise_angles_and_saturate_load_cells() {
    let spec = DisturbanceSpec::ConstantForce {
        link: 1,
        force_n: [0.0, -200.0],
        start_s: 0.0,
        end_s: 1.0,
    };
    let config = Limb3SimConfig {
        disturbances: vec![spec],
        ..Default::default()
    };
    let mut sim = Limb3Sim::new(config.clone(), None, [0.1234567, -0.3, 0.2], [0.0; 3]).unwrap();
    let reading = sim.sense();
    for j in 0..3 {
        let step = std::f64::consts::TAU / config.encoder_counts_per_rev[j];
        let counts = reading.angle_rad[j] / step;
        assert!((counts - counts.round()).abs() < 1e-6, "joint {j}");
        assert!((reading.angle_rad[j] - sim.state().0[j]).abs() <= step / 2.0 + 1e-15);
    }
    // 200 N on the 5 kg knee cell: clipped at 49 N full scale, on the normal axis.
    let full_scale = 5.0 * STANDARD_GRAVITY;
    assert!(
        reading.cuff_force_n[1]
            .iter()
            .any(|f| (f.abs() - full_scale).abs() < 1e-12),
        "{:?}",
        reading.cuff_force_n
    );
}

#[test]
fn a_hanging_mass_reads_its_weight_on_the_load_cell_at_rest() {
    // PD+G holds a pose for 3 s with 500 g on the thigh; the cell then reads m g.
    let hold = Limb3Trajectory::Sinusoid {
        offset_rad: [0.2, -0.4, 0.1],
        amplitude_rad: [0.0; 3],
        frequency_hz: 0.0,
        phase_rad: [0.0; 3],
        duration_s: 3.0,
    };
    let mut s = Limb3Scenario::new(
        Limb3ControllerConfig::PdGravity(PdGravityGains::default()),
        hold,
        3.0,
    );
    s.sim.disturbances = DisturbanceSpec::named("500g", 0).unwrap();
    let mut last = 0.0;
    run_limb3(&s, |x| last = x.interaction_force).unwrap();
    assert!(
        (last - 0.5 * STANDARD_GRAVITY).abs() < 0.05 * 0.5 * STANDARD_GRAVITY,
        "{last} N"
    );
}

#[test]
fn a_guiding_hand_moves_a_gravity_compensated_limb_along_its_target() {
    // Training: the drives only cancel gravity; the simulated therapist's hand does the rest.
    let target = Limb3Trajectory::named("gait", 8.0).unwrap();
    let gravity_only = PdGravityGains {
        kp: [0.0; 3],
        kd: [0.0; 3],
    };
    let mut s = Limb3Scenario::new(Limb3ControllerConfig::PdGravity(gravity_only), target, 8.0);
    s.sim.disturbances = vec![DisturbanceSpec::GuidingHand {
        links: [true, true, true],
        stiffness_n_per_m: 800.0,
        damping_ns_per_m: 20.0,
        max_force_n: 40.0,
        start_s: 0.0,
    }];
    let summary = run_limb3(&s, |_| {}).unwrap();
    let rms = summary.metrics.rms_error_rad;
    assert!(rms.iter().all(|e| *e < 0.05), "{rms:?}");
    assert!(
        summary.metrics.peak_interaction_force_n > 0.5,
        "the hand must be doing the work"
    );
    // Without the hand, the same limb stays put and the error is the trajectory's swing.
    s.sim.disturbances.clear();
    let idle = run_limb3(&s, |_| {}).unwrap();
    assert!(
        idle.metrics.rms_error_rad[1] > 4.0 * rms[1],
        "{:?}",
        idle.metrics.rms_error_rad
    );
}

#[test]
fn cli_run_mode_procedure_with_a_trajectory_file_and_a_saved_reference() {
    let dir = tempfile::tempdir().unwrap();
    let traj = dir.path().join("trained.csv");
    let table = TrajectoryTable {
        time_s: (0..=40).map(|k| 0.1 * f64::from(k)).collect(),
        angles_rad: (0..=40)
            .map(|k| {
                let t = 0.1 * f64::from(k);
                [0.3 * (1.5 * t).sin(), -0.2 * t.sin(), 0.05 * t]
            })
            .collect(),
    };
    let mut w = csv::Writer::from_path(&traj).unwrap();
    w.write_record(files::TRAJECTORY_CSV_HEADER).unwrap();
    for (t, q) in table.time_s.iter().zip(&table.angles_rad) {
        w.write_record([t, &q[0], &q[1], &q[2]].map(|v| v.to_string()))
            .unwrap();
    }
    w.flush().unwrap();
    let reference = dir.path().join("reference.csv");
    let bin = env!("CARGO_BIN_EXE_rehab-console");
    let run = |args: &[&str]| std::process::Command::new(bin).args(args).output().unwrap();
    let t = traj.to_str().unwrap();
    let r = reference.to_str().unwrap();
    let first = run(&[
        "simulate",
        "limb3",
        "--controller",
        "pffc",
        "--trajectory",
        t,
        "--duration",
        "4",
        "--save-reference",
        r,
        "--summary",
    ]);
    assert!(
        first.status.success(),
        "{}",
        String::from_utf8_lossy(&first.stderr)
    );
    let saved = files::read_reference(&reference).unwrap();
    assert_eq!(saved.time_s.len(), 4000);
    let loaded = run(&[
        "simulate",
        "limb3",
        "--controller",
        "pffc",
        "--trajectory",
        t,
        "--duration",
        "4",
        "--load",
        "200g",
        "--reference",
        r,
        "--summary",
    ]);
    assert!(loaded.status.success());
    let v: serde_json::Value = serde_json::from_slice(&loaded.stdout).unwrap();
    assert_eq!(v["controller"], "pffc");
    assert_eq!(v["peak_torque_error_nm"].as_array().map(Vec::len), Some(3));
    assert!(v["ise_rad2_s"][0].as_f64().unwrap() > 0.0);

    let csv_out = run(&[
        "simulate",
        "limb3",
        "--controller",
        "pid",
        "--trajectory",
        "hip-sine",
        "--duration",
        "0.5",
    ]);
    let text = String::from_utf8(csv_out.stdout).unwrap();
    let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    assert_eq!(header.len(), 29);
    assert_eq!(header[1], "q_set_hip");
    assert_eq!(text.lines().count(), 501);

    let missing = run(&[
        "simulate",
        "limb3",
        "--controller",
        "pffc",
        "--trajectory",
        "no-such-thing",
    ]);
    assert_eq!(missing.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&missing.stderr).contains("no-such-thing"));
    std::fs::write(
        dir.path().join("bad.csv"),
        "t,hip,knee,ankle\n0,0,0,0\n0,1,1,1\n",
    )
    .unwrap();
    let bad = run(&[
        "simulate",
        "limb3",
        "--controller",
        "pffc",
        "--trajectory",
        dir.path().join("bad.csv").to_str().unwrap(),
    ]);
    assert_eq!(bad.status.code(), Some(1));
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(err.contains("time must increase"), "{err}");
    for args in [
        vec!["--controller", "lqr", "--trajectory", "gait"],
        vec![
            "--controller",
            "pffc",
            "--trajectory",
            "gait",
            "--load",
            "1kg",
        ],
    ] {
        let out = std::process::Command::new(bin)
            .args(["simulate", "limb3"])
            .args(&args)
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "{args:?}");
    }
}
