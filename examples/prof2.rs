use rehab_console::control::limb3::*;
use rehab_console::device::sim::limb3::*;
use rehab_console::model::limb3::*;
use rehab_console::scenario::experiments::*;
fn main() {
    let s = limb3_run(limb3_controllers()[0], "500g", None).unwrap();
    let start = s.trajectory.setpoint(0.0);
    let mut sim = Limb3Sim::new(s.sim.clone(), None, start.q, start.qd).unwrap();
    let model = Limb3::new(Limb3Params::default());
    let mut ctrl = Limb3Controller::new(s.controller, model, DriveLimits::default());
    let mut speed = rehab_console::control::velocity::FilteredDerivative::<3>::new(40.0);
    speed.reset(sim.sense().angle_rad, start.qd);
    for k in 0..60000 {
        let t = k as f64 * 1e-3;
        let sensors = sim.sense();
        let qd = speed.update(sensors.angle_rad, 1e-3);
        let tau_h = interaction_torque(&model, &s.sim.cuffs, &sensors);
        let out = ctrl.step(&Limb3ControlInput {
            setpoint: s.trajectory.setpoint(t),
            q: sensors.angle_rad,
            qd,
            tau_h,
            dt: 1e-3,
            ..Default::default()
        });
        sim.step(out.tau, 1e-3);
    }
    println!("mean substeps {}", sim.substeps_taken() as f64 / 60000.0);
}
