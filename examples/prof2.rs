use rehab_console::scenario::experiments::*;
use rehab_console::scenario::limb3::*;
use std::time::Instant;
fn main() {
    let mut s = limb3_run(limb3_controllers()[0], "500g", None).unwrap();
    s.duration_s = 60.0;
    let t0 = Instant::now();
    let mut slow = 0;
    let mut n = 0;
    let mut prev = [0.0; 3];
    run_limb3(&s, |x| {
        n += 1;
        let v: Vec<f64> = (0..3).map(|j| (x.q[j] - prev[j]) / 1e-3).collect();
        if v.iter().any(|v| v.abs() < 0.06) {
            slow += 1;
        }
        prev = x.q;
    })
    .unwrap();
    println!(
        "{:?} slow fraction {}",
        t0.elapsed(),
        slow as f64 / n as f64
    );
    for sub in [(4, 1), (1, 1), (4, 4)] {
        s.sim.substeps = sub.0;
        s.sim.substeps_moving = sub.1;
        let t0 = Instant::now();
        run_limb3(&s, |_| {}).unwrap();
        println!("{:?} {:?}", sub, t0.elapsed());
    }
}
