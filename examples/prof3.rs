use nalgebra::*;
use rehab_console::model::limb3::*;
use rehab_console::scenario::experiments::*;
use rehab_console::scenario::limb3::*;
fn main() {
    let mut s = limb3_run(limb3_controllers()[0], "500g", None).unwrap();
    s.duration_s = 5.0;
    run_limb3(&s, |_| {}).unwrap();
    let p = rehab_console::device::sim::limb3::default_plant_mismatch();
    let m = Limb3::new(p);
    let mut worst: f64 = 0.0;
    for k in 0..1000 {
        let t = k as f64 * 0.004;
        let sp = s.trajectory.setpoint(t);
        let q = Vector3::from(sp.q);
        let mm = m.mass_matrix(&q);
        let kf = Matrix3::from_diagonal(&Vector3::from(
            p.friction.map(|f| f.static_nm / f.regularisation_rad_per_s),
        ));
        let a = mm.try_inverse().unwrap() * kf;
        let e = a.eigenvalues().map(|e| e.max()).unwrap_or(0.0);
        let ev = nalgebra::linalg::SymmetricEigen::new(mm).eigenvalues;
        worst = worst.max(e);
        if k == 0 {
            println!("eig M {:?} ", ev);
        }
    }
    println!("max eig M^-1 Kf = {worst}");
}
