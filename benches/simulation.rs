//! Offline simulation of 60 s of each device. Throughput is reported in simulated
//! milliseconds per second, so "thrpt: 1.5 Melem/s" reads as 1500x faster than real time.

// A benchmark that cannot set up has nothing to measure: failing loudly is right.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use rehab_console::control::bws::BwsControllerKind;
use rehab_console::scenario::bws::{run_bws, BwsScenario};
use rehab_console::scenario::experiments::{limb3_controllers, limb3_run};
use rehab_console::scenario::limb3::run_limb3;

const SIMULATED_S: f64 = 60.0;

fn offline(c: &mut Criterion) {
    let mut group = c.benchmark_group("offline_60s");
    group.sample_size(10);
    group.throughput(Throughput::Elements((SIMULATED_S * 1000.0) as u64));
    if let Some(mut bws) = BwsScenario::variant(3, BwsControllerKind::PdCompensated) {
        bws.duration_s = SIMULATED_S;
        group.bench_function("bws_variant3_pdc_20khz", |b| {
            b.iter(|| run_bws(&bws, usize::MAX, |_| {}))
        });
    }
    if let Ok(mut limb) = limb3_run(limb3_controllers()[0], "500g", None) {
        limb.duration_s = SIMULATED_S;
        group.bench_function("limb3_pffc_500g_1khz", |b| {
            b.iter(|| run_limb3(&limb, |_| {}))
        });
    }
    group.finish();
}

criterion_group!(benches, offline);
criterion_main!(benches);
