//! The limb dynamics against independent references: a recursive Newton-Euler written here
//! from scratch (not sharing code with the Lagrangian closed form), numbers from Pinocchio
//! (tools/pinocchio_reference.py), finite differences of the energy, and energy
//! conservation of the unforced frictionless limb.

// Tests may panic: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use nalgebra::{Matrix3, Vector2, Vector3};
use proptest::prelude::*;
use rehab_console::device::sim::integrator::rk4_step;
use rehab_console::model::friction::JointFriction;
use rehab_console::model::limb3::{Limb3, Limb3Params, Link, LinkPoint};

fn cross(a: Vector2<f64>, b: Vector2<f64>) -> f64 {
    a.x * b.y - a.y * b.x
}

/// Planar recursive Newton-Euler. `bodies[i]` are (mass, com distance, inertia about com)
/// rigidly on link i, so a payload can be a second body instead of being folded in.
fn rnea(
    lengths: [f64; 3],
    bodies: &[(usize, f64, f64, f64)],
    gravity: Vector2<f64>,
    q: &Vector3<f64>,
    qd: &Vector3<f64>,
    qdd: &Vector3<f64>,
) -> Vector3<f64> {
    let mut phi = [0.0; 3];
    let mut omega = [0.0; 3];
    let mut alpha = [0.0; 3];
    let mut origin_acc = [Vector2::zeros(); 4];
    // Gravity as an upward acceleration of the base.
    origin_acc[0] = -gravity;
    for i in 0..3 {
        phi[i] = if i == 0 { q[0] } else { phi[i - 1] + q[i] };
        omega[i] = if i == 0 { qd[0] } else { omega[i - 1] + qd[i] };
        alpha[i] = if i == 0 {
            qdd[0]
        } else {
            alpha[i - 1] + qdd[i]
        };
        let u = Vector2::new(phi[i].cos(), phi[i].sin());
        let n = Vector2::new(-u.y, u.x);
        origin_acc[i + 1] =
            origin_acc[i] + alpha[i] * lengths[i] * n - omega[i] * omega[i] * lengths[i] * u;
    }
    let mut force_from_child = Vector2::zeros();
    let mut moment_from_child = 0.0;
    let mut tau = Vector3::zeros();
    for i in (0..3).rev() {
        let u = Vector2::new(phi[i].cos(), phi[i].sin());
        let n = Vector2::new(-u.y, u.x);
        let mut f = force_from_child;
        let mut moment = moment_from_child + cross(lengths[i] * u, force_from_child);
        for &(link, m, c, inertia) in bodies {
            if link != i {
                continue;
            }
            let a_c = origin_acc[i] + alpha[i] * c * n - omega[i] * omega[i] * c * u;
            f += m * a_c;
            moment += cross(c * u, m * a_c) + inertia * alpha[i];
        }
        tau[i] = moment;
        force_from_child = f;
        moment_from_child = moment;
    }
    tau
}

fn seed_bodies() -> Vec<(usize, f64, f64, f64)> {
    let p = Limb3Params::default();
    p.links
        .iter()
        .enumerate()
        .map(|(i, l)| (i, l.mass_kg, l.com_m, l.inertia_kgm2))
        .collect()
}

fn lengths() -> [f64; 3] {
    let p = Limb3Params::default();
    [
        p.links[0].length_m,
        p.links[1].length_m,
        p.links[2].length_m,
    ]
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * (1.0 + b.abs())
}

#[test]
fn matches_pinocchio_to_1e_9() {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/limb3_pinocchio.json"
    ))
    .unwrap();
    let doc: serde_json::Value = serde_json::from_str(&text).unwrap();
    let mut checked = 0;
    for set in doc["sets"].as_array().unwrap() {
        let g: Vec<f64> = serde_json::from_value(set["gravity"].clone()).unwrap();
        let params = Limb3Params {
            gravity_mps2: [g[0], g[1]],
            ..Limb3Params::default()
        };
        let model = Limb3::new(params);
        for case in set["cases"].as_array().unwrap() {
            let v = |k: &str| -> Vector3<f64> {
                Vector3::from_vec(serde_json::from_value(case[k].clone()).unwrap())
            };
            let (q, qd, qdd) = (v("q"), v("qd"), v("qdd"));
            let m_ref: Vec<Vec<f64>> = serde_json::from_value(case["M"].clone()).unwrap();
            let m = model.mass_matrix(&q);
            for i in 0..3 {
                for j in 0..3 {
                    assert!(
                        (m[(i, j)] - m_ref[i][j]).abs() < 1e-9,
                        "M[{i}][{j}] {} vs {}",
                        m[(i, j)],
                        m_ref[i][j]
                    );
                }
            }
            let checks = [
                ("coriolis", model.coriolis(&q, &qd), v("coriolis")),
                ("gravity", model.gravity(&q), v("gravity")),
                ("tau", model.inverse_dynamics(&q, &qd, &qdd), v("tau")),
            ];
            for (name, ours, theirs) in checks {
                assert!((ours - theirs).amax() < 1e-9, "{name}: {ours} vs {theirs}");
            }
            checked += 1;
        }
    }
    assert_eq!(checked, 35);
}

proptest! {
    #[test]
    fn inverse_dynamics_matches_newton_euler(
        q in prop::array::uniform3(-4.0f64..4.0),
        qd in prop::array::uniform3(-5.0f64..5.0),
        qdd in prop::array::uniform3(-20.0f64..20.0),
        gx in -5.0f64..5.0,
    ) {
        let gravity = Vector2::new(gx, -9.81);
        let model = Limb3::new(Limb3Params { gravity_mps2: [gx, -9.81], ..Limb3Params::default() });
        let (q, qd, qdd) = (Vector3::from(q), Vector3::from(qd), Vector3::from(qdd));
        let ours = model.inverse_dynamics(&q, &qd, &qdd);
        let reference = rnea(lengths(), &seed_bodies(), gravity, &q, &qd, &qdd);
        prop_assert!((ours - reference).amax() < 1e-9, "{} vs {}", ours, reference);
        // Each term on its own.
        let zero = Vector3::zeros();
        let cor = rnea(lengths(), &seed_bodies(), Vector2::zeros(), &q, &qd, &zero);
        prop_assert!((model.coriolis(&q, &qd) - cor).amax() < 1e-9);
        let grav = rnea(lengths(), &seed_bodies(), gravity, &q, &zero, &zero);
        prop_assert!((model.gravity(&q) - grav).amax() < 1e-9);
    }

    #[test]
    fn mass_matrix_is_symmetric_positive_definite(q in prop::array::uniform3(-10.0f64..10.0)) {
        let m = Limb3::new(Limb3Params::default()).mass_matrix(&Vector3::from(q));
        prop_assert!((m - m.transpose()).amax() == 0.0);
        let eig = m.symmetric_eigenvalues();
        prop_assert!(eig.min() > 1e-4, "{}", eig);
    }

    #[test]
    fn m_dot_minus_2c_is_skew_symmetric(
        q in prop::array::uniform3(-4.0f64..4.0),
        qd in prop::array::uniform3(-5.0f64..5.0),
    ) {
        let model = Limb3::new(Limb3Params::default());
        let (q, qd) = (Vector3::from(q), Vector3::from(qd));
        let h = 1e-6;
        let m_dot: Matrix3<f64> = (model.mass_matrix(&(q + h * qd)) - model.mass_matrix(&(q - h * qd))) / (2.0 * h);
        let n = m_dot - 2.0 * model.coriolis_matrix(&q, &qd);
        prop_assert!((n + n.transpose()).amax() < 1e-7, "{}", n + n.transpose());
        // And the matrix form agrees with the vector the simulator uses.
        prop_assert!((model.coriolis_matrix(&q, &qd) * qd - model.coriolis(&q, &qd)).amax() < 1e-12);
    }

    #[test]
    fn gravity_is_the_gradient_of_potential_energy(q in prop::array::uniform3(-4.0f64..4.0)) {
        let model = Limb3::new(Limb3Params::default());
        let q = Vector3::from(q);
        let g = model.gravity(&q);
        for j in 0..3 {
            let mut dq = Vector3::zeros();
            dq[j] = 1e-6;
            let fd = (model.potential_energy(&(q + dq)) - model.potential_energy(&(q - dq))) / 2e-6;
            prop_assert!(close(fd, g[j], 1e-6), "joint {}: {} vs {}", j, fd, g[j]);
        }
    }

    #[test]
    fn point_jacobian_and_bias_match_finite_differences(
        q in prop::array::uniform3(-4.0f64..4.0),
        qd in prop::array::uniform3(-3.0f64..3.0),
        link in 0usize..3,
        frac in 0.0f64..1.0,
    ) {
        let model = Limb3::new(Limb3Params::default());
        let (q, qd) = (Vector3::from(q), Vector3::from(qd));
        let point = LinkPoint { link, distance_m: frac * model.params().links[link].length_m };
        let h = 1e-6;
        let v_fd = (model.point_in_base(&(q + h * qd), point) - model.point_in_base(&(q - h * qd), point)) / (2.0 * h);
        prop_assert!((model.point_jacobian(&q, point) * qd - v_fd).amax() < 1e-7);
        // d/dt (J q') at q'' = 0 is the bias term.
        let jv = |qq: &Vector3<f64>| model.point_jacobian(qq, point) * qd;
        let a_fd = (jv(&(q + h * qd)) - jv(&(q - h * qd))) / (2.0 * h);
        prop_assert!((model.point_acceleration_bias(&q, &qd, point) - a_fd).amax() < 1e-6);
    }

    #[test]
    fn forward_dynamics_inverts_inverse_dynamics(
        q in prop::array::uniform3(-4.0f64..4.0),
        qd in prop::array::uniform3(-5.0f64..5.0),
        tau in prop::array::uniform3(-10.0f64..10.0),
    ) {
        let model = Limb3::new(Limb3Params { friction: [JointFriction::none(); 3], ..Default::default() });
        let (q, qd, tau) = (Vector3::from(q), Vector3::from(qd), Vector3::from(tau));
        let qdd = model.forward_dynamics(&q, &qd, &tau).unwrap();
        prop_assert!((model.inverse_dynamics(&q, &qd, &qdd) - tau).amax() < 1e-9);
    }
}

#[test]
fn a_point_mass_folded_into_a_link_equals_a_separate_body() {
    let mut params = Limb3Params::default();
    let (mass, at) = (0.5, 0.2);
    params.links[0] = params.links[0].with_point_mass(mass, at);
    let model = Limb3::new(params);
    let mut bodies = seed_bodies();
    bodies.push((0, mass, at, 0.0));
    let q = Vector3::new(0.3, -0.7, 1.1);
    let qd = Vector3::new(1.0, -2.0, 0.5);
    let qdd = Vector3::new(3.0, 1.0, -4.0);
    let reference = rnea(lengths(), &bodies, Vector2::new(0.0, -9.81), &q, &qd, &qdd);
    assert!((model.inverse_dynamics(&q, &qd, &qdd) - reference).amax() < 1e-9);
    assert_eq!(
        Link::uniform_rod(1.0, 1.0).with_point_mass(0.0, 0.3),
        Link::uniform_rod(1.0, 1.0)
    );
}

#[test]
fn unforced_frictionless_limb_conserves_energy_for_10_s() {
    let model = Limb3::new(Limb3Params {
        friction: [JointFriction::none(); 3],
        ..Default::default()
    });
    let energy = |y: &[f64; 6]| {
        let q = Vector3::new(y[0], y[1], y[2]);
        let qd = Vector3::new(y[3], y[4], y[5]);
        model.kinetic_energy(&q, &qd) + model.potential_energy(&q)
    };
    // Released from a bent pose, the triple pendulum swings chaotically through large speeds.
    let mut y = [0.4, -1.0, 0.8, 0.0, 2.0, -3.0];
    let e0 = energy(&y);
    let swing = model.potential_energy(&Vector3::new(std::f64::consts::FRAC_PI_2, 0.0, 0.0))
        - model.potential_energy(&Vector3::new(-std::f64::consts::FRAC_PI_2, 0.0, 0.0));
    let h = 1e-4;
    let mut max_drift: f64 = 0.0;
    let mut max_speed: f64 = 0.0;
    for k in 0..100_000 {
        y = rk4_step(f64::from(k) * h, &y, h, |_, y| {
            let q = Vector3::new(y[0], y[1], y[2]);
            let qd = Vector3::new(y[3], y[4], y[5]);
            let qdd = model.forward_dynamics(&q, &qd, &Vector3::zeros()).unwrap();
            [y[3], y[4], y[5], qdd[0], qdd[1], qdd[2]]
        });
        max_drift = max_drift.max((energy(&y) - e0).abs());
        max_speed = max_speed.max(y[5].abs());
    }
    assert!(
        max_speed > 5.0,
        "the test must exercise fast motion, peak ankle speed {max_speed}"
    );
    assert!(
        max_drift < 1e-8 * swing,
        "energy drift {max_drift} J against a swing of {swing} J"
    );
}

#[test]
fn cli_dynamics_prints_the_library_values() {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_rehab-console"))
        .args([
            "dynamics",
            "--q",
            "0.1,-0.4,0.25",
            "--qd",
            "0.5,1,-2",
            "--qdd",
            "-1,2,0.5",
        ])
        .output()
        .unwrap();
    assert!(out.status.success());
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let model = Limb3::new(Limb3Params::default());
    let (q, qd, qdd) = (
        Vector3::new(0.1, -0.4, 0.25),
        Vector3::new(0.5, 1.0, -2.0),
        Vector3::new(-1.0, 2.0, 0.5),
    );
    let tau: Vec<f64> = serde_json::from_value(v["tau"].clone()).unwrap();
    let reference = rnea(
        lengths(),
        &seed_bodies(),
        Vector2::new(0.0, -9.81),
        &q,
        &qd,
        &qdd,
    );
    for j in 0..3 {
        assert!((tau[j] - reference[j]).abs() < 1e-9);
    }
    let m: Vec<Vec<f64>> = serde_json::from_value(v["M"].clone()).unwrap();
    assert_eq!(m.len(), 3);
    assert!((m[0][1] - model.mass_matrix(&q)[(0, 1)]).abs() < 1e-15);
    for key in ["coriolis", "gravity"] {
        assert_eq!(v[key].as_array().map(Vec::len), Some(3));
    }
}

#[test]
fn cli_rejects_bad_vectors_without_panicking() {
    for bad in [["--q", "1,2"], ["--q", "1,x,3"], ["--q", "1,NaN,3"]] {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_rehab-console"))
            .args([
                "dynamics", bad[0], bad[1], "--qd", "0,0,0", "--qdd", "0,0,0",
            ])
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "{bad:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains("--q"), "{err}");
        assert!(!err.contains("panicked"), "{err}");
    }
}

/// The seed's eqs. (1)-(3): the product of DH matrices `A_i` with `alpha = d = 0`, `a = l_i`.
fn dh_tip(q: &Vector3<f64>) -> [Vector2<f64>; 3] {
    let l = lengths();
    let mut t = nalgebra::Matrix4::<f64>::identity();
    let mut out = [Vector2::zeros(); 3];
    for i in 0..3 {
        let (s, c) = q[i].sin_cos();
        #[rustfmt::skip]
        let a = nalgebra::Matrix4::new(
            c, -s, 0.0, l[i] * c,
            s, c, 0.0, l[i] * s,
            0.0, 0.0, 1.0, 0.0,
            0.0, 0.0, 0.0, 1.0,
        );
        t *= a;
        out[i] = Vector2::new(t[(0, 3)], t[(1, 3)]);
    }
    out
}

proptest! {
    #[test]
    fn forward_kinematics_is_the_seeds_dh_product(q in prop::array::uniform3(-4.0f64..4.0)) {
        let model = Limb3::new(Limb3Params::default());
        let q = Vector3::from(q);
        let joints = model.joint_positions(&q);
        let dh = dh_tip(&q);
        prop_assert_eq!(joints[0], Vector2::zeros());
        for i in 0..3 {
            prop_assert!((joints[i + 1] - dh[i]).amax() < 1e-12);
            let end = LinkPoint { link: i, distance_m: lengths()[i] };
            prop_assert!((model.point_in_base(&q, end) - dh[i]).amax() < 1e-12);
        }
    }
}
