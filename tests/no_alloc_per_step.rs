//! "Pure and allocation-free per step": a counting global allocator around many steps of
//! each controller and simulator (the engine's tick will be built from exactly these calls).

// Tests may panic: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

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

thread_local! {
    // Per thread: the test harness runs tests in parallel threads, and their allocations
    // must not count against each other. A const-initialised Cell needs no allocation.
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocations_during(f: impl FnOnce()) -> usize {
    let before = ALLOCATIONS.with(Cell::get);
    f();
    ALLOCATIONS.with(Cell::get) - before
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

#[test]
fn engine_ticks_do_not_allocate_in_any_mode() {
    use rehab_console::device::sim::device::{SimBwsDevice, SimLimb3Device};
    use rehab_console::device::Device;
    use rehab_console::engine::core::{BwsOptions, EngineCommand, EngineConfig, EngineCore};
    use rehab_console::engine::mode::{JointMask, Request};
    use rehab_console::engine::timing::TickTiming;
    use rehab_console::scenario::limb3::ReferenceTorque;

    let trajectory = Limb3Trajectory::named("gait", 4.0).unwrap();
    let start = trajectory.setpoint(0.0);
    let sim = Limb3Sim::new(Limb3SimConfig::default(), None, start.q, start.qd).unwrap();
    let (mut core, mut q) = EngineCore::new(SimLimb3Device::new(sim), EngineConfig::default());
    let reference = ReferenceTorque {
        time_s: vec![0.0, 10.0],
        tau_r_nm: vec![[0.0; 3]; 2],
        tau_joint_nm: vec![[0.0; 3]; 2],
    };
    let mut timing = TickTiming::new(std::time::Duration::from_millis(1)).unwrap();
    // Commands are boxed on the async side, before the counting starts.
    let commands = vec![
        EngineCommand::LoadTrajectory(Box::new(trajectory)),
        EngineCommand::LoadReference(Box::new(reference)),
        EngineCommand::Request(Request::Calibrate),
    ];
    for c in commands {
        q.commands.push(c).unwrap();
    }
    let mut t = std::time::Duration::ZERO;
    let mut step = |core: &mut EngineCore<SimLimb3Device>,
                    q: &mut rehab_console::engine::core::EngineQueues,
                    requests: &[Request]| {
        for r in requests {
            q.commands.push(EngineCommand::Request(*r)).unwrap();
        }
        for _ in 0..1500 {
            let _ = q.commands.push(EngineCommand::Heartbeat);
            core.tick();
            t += std::time::Duration::from_millis(1);
            timing.record(t, t + std::time::Duration::from_micros(5));
            while q.samples.pop().is_ok() {}
            while q.events.pop().is_ok() {}
        }
        let _ = timing.summary();
    };
    step(&mut core, &mut q, &[]);
    let phases = [
        vec![
            Request::Stop,
            Request::StartTraining {
                joints: JointMask::one(1),
            },
        ],
        vec![
            Request::Stop,
            Request::StartRun {
                joints: JointMask::ALL,
            },
        ],
        vec![Request::Pause],
        vec![Request::Resume],
        vec![Request::EStop],
        vec![Request::ResetStop],
    ];
    let mut count = 0;
    for (i, requests) in phases.iter().enumerate() {
        let c = allocations_during(|| step(&mut core, &mut q, requests));
        assert_eq!(c, 0, "phase {i} ({requests:?}) allocated {c} times");
        count += c;
    }
    assert_eq!(count, 0, "{count} allocations in the limb engine's ticks");

    // The unit as the seed simulates it (torque law at 20 kHz) and behind a speed-mode drive.
    let bws = || BwsSim::new(BwsSimConfig::default(), BwsState::default());
    let servo = rehab_console::device::sim::servo::SpeedServo::new(
        Default::default(),
        BwsSimConfig::default().plant.inertia_kgm2,
    );
    for device in [
        SimBwsDevice::new(bws()),
        SimBwsDevice::with_speed_servo(bws(), servo),
    ] {
        let drive = device.bws_drive();
        let (mut core, mut q) = EngineCore::new(device, EngineConfig::default());
        q.commands
            .push(EngineCommand::SetBwsOptions(BwsOptions {
                support_force_n: 200.0,
                pattern: PassivePattern::HealthyGait,
                ..Default::default()
            }))
            .unwrap();
        let count = allocations_during(|| {
            q.commands
                .push(EngineCommand::Request(Request::StartBws))
                .unwrap();
            for _ in 0..3000 {
                let _ = q.commands.push(EngineCommand::Heartbeat);
                core.tick();
                while q.samples.pop().is_ok() {}
                while q.events.pop().is_ok() {}
            }
        });
        assert_eq!(
            count, 0,
            "{count} allocations in the BWS engine's ticks ({drive:?} drive)"
        );
    }
}
