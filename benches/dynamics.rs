//! One limb dynamics evaluation, and one full controller + plant step for each device.

// A benchmark that cannot set up has nothing to measure: failing loudly is right.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use nalgebra::Vector3;
use rehab_console::control::bws::{BwsController, BwsControllerKind, BwsGains};
use rehab_console::control::limb3::{
    DriveLimits, Limb3ControlInput, Limb3Controller, Limb3ControllerConfig, PffcGains,
};
use rehab_console::control::trajectory::{Limb3Trajectory, PassivePattern};
use rehab_console::device::sim::bws::{BwsSim, BwsSimConfig};
use rehab_console::device::sim::limb3::{interaction_torque, Limb3Sim, Limb3SimConfig};
use rehab_console::model::bws::{BwsParams, BwsState};
use rehab_console::model::limb3::{Limb3, Limb3Params};

fn dynamics(c: &mut Criterion) {
    let model = Limb3::new(Limb3Params::default());
    let q = Vector3::new(0.3, -0.6, 0.2);
    let qd = Vector3::new(0.5, -1.0, 2.0);
    let qdd = Vector3::new(1.0, 2.0, -3.0);
    c.bench_function("limb3/inverse_dynamics", |b| {
        b.iter(|| model.inverse_dynamics(black_box(&q), black_box(&qd), black_box(&qdd)))
    });
    c.bench_function("limb3/forward_dynamics", |b| {
        b.iter(|| model.forward_dynamics(black_box(&q), black_box(&qd), black_box(&qdd)))
    });
}

fn steps(c: &mut Criterion) {
    let trajectory = Limb3Trajectory::named("gait", 60.0)
        .unwrap_or_else(|| Limb3Trajectory::gait(4.0, 0.6, 60.0));
    let start = trajectory.setpoint(0.0);
    let config = Limb3SimConfig::default();
    let cuffs = config.cuffs;
    let mut sim = Limb3Sim::new(config, None, start.q, start.qd).unwrap();
    let model = Limb3::new(Limb3Params::default());
    let mut ctrl = Limb3Controller::new(
        Limb3ControllerConfig::Pffc(PffcGains::default()),
        model,
        DriveLimits::default(),
    );
    let mut t = 0.0;
    c.bench_function("limb3/pffc_plus_plant_tick_1ms", |b| {
        b.iter(|| {
            let sensors = sim.sense();
            let tau_h = interaction_torque(&model, &cuffs, &sensors);
            let out = ctrl.step(&Limb3ControlInput {
                setpoint: trajectory.setpoint(t),
                q: sensors.angle_rad,
                tau_h,
                dt: 1e-3,
                ..Default::default()
            });
            sim.step(out.tau, 1e-3);
            t += 1e-3;
        })
    });

    let mut bws = BwsSim::new(BwsSimConfig::default(), BwsState::default());
    let mut law = BwsController::new(
        BwsControllerKind::PdCompensated,
        BwsGains::default(),
        BwsParams::default(),
    );
    let mut tb = 0.0;
    c.bench_function("bws/pdc_plus_plant_substep_50us", |b| {
        b.iter(|| {
            let s = bws.state();
            let out = law.step(&s, &PassivePattern::HealthyGait.setpoint(tb), 300.0, 5e-5);
            bws.step(out.m_z, 300.0, 5e-5);
            tb += 5e-5;
        })
    });
}

fn engine_tick(c: &mut Criterion) {
    use rehab_console::device::sim::device::SimLimb3Device;
    use rehab_console::engine::core::{EngineCommand, EngineConfig, EngineCore};
    use rehab_console::engine::mode::{JointMask, Request};
    // Long enough that the Run never finishes inside the measurement.
    let trajectory = Limb3Trajectory::gait(4.0, 0.6, 1.0e6);
    let start = trajectory.setpoint(0.0);
    let sim = Limb3Sim::new(Limb3SimConfig::default(), None, start.q, start.qd).unwrap();
    let (mut core, mut q) = EngineCore::new(SimLimb3Device::new(sim), EngineConfig::default());
    q.commands
        .push(EngineCommand::LoadTrajectory(Box::new(trajectory)))
        .unwrap();
    q.commands
        .push(EngineCommand::Request(Request::StartRun {
            joints: JointMask::ALL,
        }))
        .unwrap();
    let mut k = 0u64;
    c.bench_function("engine/limb3_run_pffc_tick", |b| {
        b.iter(|| {
            if k % 100 == 0 {
                let _ = q.commands.push(EngineCommand::Heartbeat);
            }
            core.tick();
            while q.samples.pop().is_ok() {}
            k += 1;
        })
    });
}

criterion_group!(benches, dynamics, steps, engine_tick);
criterion_main!(benches);
