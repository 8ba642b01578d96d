use rehab_console::control::limb3::*;
use rehab_console::control::trajectory::Limb3Trajectory;
use rehab_console::device::sim::limb3::*;
use rehab_console::model::limb3::*;
use std::time::Instant;
fn main() {
    let n = 200_000;
    let traj = Limb3Trajectory::named("gait", 60.0).unwrap();
    let t0 = Instant::now();
    let mut acc = 0.0;
    for k in 0..n {
        acc += traj.setpoint(k as f64 * 1e-3).q[0];
    }
    println!("setpoint {:?}/call {}", t0.elapsed() / n, acc);
    let start = traj.setpoint(0.0);
    let config = Limb3SimConfig::default();
    let cuffs = config.cuffs;
    let mut sim = Limb3Sim::new(config, None, start.q, start.qd).unwrap();
    let t0 = Instant::now();
    for _ in 0..n {
        acc += sim.sense().angle_rad[0];
    }
    println!("sense {:?}/call", t0.elapsed() / n);
    let t0 = Instant::now();
    for _ in 0..n {
        sim.step([1.0, 0.3, 0.1], 1e-3);
    }
    println!("step {:?}/call", t0.elapsed() / n);
    let model = Limb3::new(Limb3Params::default());
    let s = sim.sense();
    let t0 = Instant::now();
    for _ in 0..n {
        acc += interaction_torque(&model, &cuffs, &s)[0];
    }
    println!("interaction {:?}/call", t0.elapsed() / n);
    let mut ctrl = Limb3Controller::new(
        Limb3ControllerConfig::Pffc(PffcGains::default()),
        model,
        DriveLimits::default(),
    );
    let t0 = Instant::now();
    for _ in 0..n {
        acc += ctrl
            .step(&Limb3ControlInput {
                dt: 1e-3,
                ..Default::default()
            })
            .tau[0];
    }
    println!("ctrl {:?}/call {}", t0.elapsed() / n, acc);
    let plant = *sim.plant();
    let pts = cuffs;
    let zero = [nalgebra::Vector2::zeros(); 3];
    let t0 = Instant::now();
    for k in 0..n {
        let q = nalgebra::Vector3::new(k as f64 * 1e-5, 0.2, 0.3);
        acc += plant
            .forward_dynamics_with_forces(&q, &q, &q, &pts, &zero)
            .unwrap()[0];
    }
    println!("fdwf {:?}/call {}", t0.elapsed() / n, acc);
    let t0 = Instant::now();
    for k in 0..n {
        let q = nalgebra::Vector3::new(k as f64 * 1e-5, 0.2, 0.3);
        acc += plant.mass_matrix(&q)[0];
    }
    println!("M {:?}/call {}", t0.elapsed() / n, acc);
    let t0 = Instant::now();
    for k in 0..n {
        let q = nalgebra::Vector3::new(k as f64 * 1e-5, 0.2, 0.3);
        acc += plant.coriolis(&q, &q)[0];
    }
    println!("C {:?}/call {}", t0.elapsed() / n, acc);
    let t0 = Instant::now();
    for k in 0..n {
        let q = nalgebra::Vector3::new(k as f64 * 1e-5, 0.2, 0.3);
        acc += plant.friction(&q)[0];
    }
    println!("F {:?}/call {}", t0.elapsed() / n, acc);
    let t0 = Instant::now();
    for k in 0..n {
        let q = nalgebra::Vector3::new(k as f64 * 1e-5, 0.2, 0.3);
        acc += plant.mass_matrix(&q).cholesky().unwrap().solve(&q)[0];
    }
    println!("chol {:?}/call {}", t0.elapsed() / n, acc);
}
#[allow(dead_code)]
fn more() {}
