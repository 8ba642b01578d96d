//! "Pure and allocation-free per step": a counting global allocator around many steps of
//! each controller and simulator (the engine's tick will be built from exactly these calls).

// Tests may panic: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use rehab_console::control::bws::{BwsController, BwsControllerKind, BwsGains};
use rehab_console::control::limb3::{
    DriveLimits, Limb3ControlInput, Limb3Controller, Limb3ControllerConfig, PffcGains, PidGains,
};
use rehab_console::control::trajectory::{Limb3Trajectory, PassivePattern};
use rehab_console::control::velocity::FilteredDerivative;
use rehab_console::device::sim::bws::{BwsSim, BwsSimConfig};
use rehab_console::device::sim::disturbance::DisturbanceSpec;
use rehab_console::device::sim::limb3::{interaction_torque, Limb3Sim, Limb3SimConfig};
use rehab_console::model::bws::{BwsParams, BwsState};
use rehab_console::model::limb3::{Limb3, Limb3Params};

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocations_during(f: impl FnOnce()) -> usize {
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    f();
    ALLOCATIONS.load(Ordering::Relaxed) - before
}

#[test]
fn limb_and_bws_steps_do_not_allocate() {
    // Set-up may allocate (trajectories, disturbance lists); the steps may not.
    let trajectory = Limb3Trajectory::named("gait", 10.0).unwrap();
    let config = Limb3SimConfig {
        disturbances: vec![
            DisturbanceSpec::HangingMass {
                link: 0,
                mass_kg: 0.5,
            },
            DisturbanceSpec::named("push", 1).unwrap().remove(0),
            DisturbanceSpec::GuidingHand {
                links: [false, false, true],
                stiffness_n_per_m: 100.0,
                damping_ns_per_m: 2.0,
                max_force_n: 10.0,
                start_s: 0.0,
            },
        ],
        ..Default::default()
    };
    let cuffs = config.cuffs;
    let start = trajectory.setpoint(0.0);
    let mut sim = Limb3Sim::new(config, Some(&trajectory), start.q, start.qd).unwrap();
    let model = Limb3::new(Limb3Params::default());
    let mut pffc = Limb3Controller::new(
        Limb3ControllerConfig::Pffc(PffcGains::default()),
        model,
        DriveLimits::default(),
    );
    let mut pid = Limb3Controller::new(
        Limb3ControllerConfig::Pid(PidGains::default()),
        model,
        DriveLimits::default(),
    );
    let mut speed = FilteredDerivative::<3>::new(40.0);
    let mut bws = BwsSim::new(BwsSimConfig::mismatched(), BwsState::default());
    let mut law = BwsController::new(
        BwsControllerKind::PdCompensated,
        BwsGains::default(),
        BwsParams::default(),
    );

    let count = allocations_during(|| {
        for k in 0..3000 {
            let t = f64::from(k) * 1e-3;
            let sensors = sim.sense();
            let qd = speed.update(sensors.angle_rad, 1e-3);
            let tau_h = interaction_torque(&model, &cuffs, &sensors);
            let input = Limb3ControlInput {
                setpoint: trajectory.setpoint(t),
                q: sensors.angle_rad,
                qd,
                tau_h,
                dt: 1e-3,
                ..Default::default()
            };
            let _ = pid.step(&input);
            let out = pffc.step(&input);
            sim.step(out.tau, 1e-3);
            for i in 0..20 {
                let state = bws.sense().state();
                let ts = t + f64::from(i) * 5e-5;
                let m = law.step(
                    &state,
                    &PassivePattern::PatientGait.setpoint(ts),
                    300.0,
                    5e-5,
                );
                bws.step(m.m_z, 300.0, 5e-5);
            }
        }
    });
    assert_eq!(count, 0, "{count} allocations in 3000 ticks");
    // The counter does count: a Vec allocates.
    assert!(allocations_during(|| drop(std::hint::black_box(vec![1u8; 16]))) > 0);
}
