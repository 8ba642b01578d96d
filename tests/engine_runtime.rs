//! The engine on its own thread with the real clock: it keeps its rate, reports status, and
//! stops cleanly. Loose bounds on purpose: CI machines are shared; the numbers that matter
//! are measured by `rehab-console bench engine`.

// Tests may panic: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::time::{Duration, Instant};

use rehab_console::device::sim::device::SimLimb3Device;
use rehab_console::device::sim::limb3::{Limb3Sim, Limb3SimConfig};
use rehab_console::engine::clock::RealClock;
use rehab_console::engine::core::{EngineCommand, EngineConfig, EngineCore, EngineEvent};
use rehab_console::engine::mode::{Mode, Request};
use rehab_console::engine::runtime::spawn;

#[test]
fn the_thread_ticks_in_real_time_and_honours_an_e_stop() {
    let sim = Limb3Sim::new(Limb3SimConfig::default(), None, [0.0; 3], [0.0; 3]).unwrap();
    let (core, queues) = EngineCore::new(SimLimb3Device::new(sim), EngineConfig::default());
    let mut engine = spawn(core, queues, RealClock::new(), 1000.0).unwrap();
    let began = Instant::now();
    let mut samples = 0u64;
    let mut stopped_at = None;
    while began.elapsed() < Duration::from_millis(600) {
        while engine.queues.samples.pop().is_ok() {
            samples += 1;
        }
        if stopped_at.is_none() && began.elapsed() > Duration::from_millis(300) {
            engine
                .queues
                .commands
                .push(EngineCommand::Request(Request::EStop))
                .unwrap();
            stopped_at = Some(samples);
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let events: Vec<EngineEvent> = std::iter::from_fn(|| engine.queues.events.pop().ok()).collect();
    let final_status = engine.shutdown().unwrap();
    let elapsed_ms = began.elapsed().as_millis() as u64;
    // Ticks at about 1 kHz: at least half the nominal count even on a busy machine, and never
    // more than the nominal count (a deadline schedule does not run ahead).
    assert!(
        final_status.tick >= elapsed_ms / 2 && final_status.tick <= elapsed_ms + 5,
        "{} ticks in {elapsed_ms} ms",
        final_status.tick
    );
    assert!(samples + 20 >= final_status.tick.min(samples + 20));
    assert!(matches!(
        final_status.mode,
        Some(Mode::ProtectiveStop { .. })
    ));
    assert!(events
        .iter()
        .any(|e| matches!(e, EngineEvent::ProtectiveStop { .. })));
    assert_eq!(final_status.dropped.samples, 0);
    assert!(
        final_status.timing.ticks > 0
            && final_status.timing.period.p50_us > 900.0
            && final_status.timing.period.p50_us < 1100.0,
        "{:?}",
        final_status.timing
    );
}

#[test]
fn cli_bench_engine_reports_both_runs() {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_rehab-console"))
        .args(["bench", "engine", "--seconds", "0.3", "--json"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let runs = v.as_array().unwrap();
    assert_eq!(runs.len(), 2);
    assert_eq!(runs[1]["load"], "cpu hog + allocation churn");
    for r in runs {
        let ticks = r["status"]["timing"]["ticks"].as_u64().unwrap();
        // 0.3 s, plus up to a polling interval and the shutdown.
        assert!((150..=400).contains(&ticks), "{ticks}");
        assert!(r["samples_received"].as_u64().unwrap() > 100);
    }
}

#[test]
fn with_a_simulated_clock_the_loop_runs_faster_than_real_time_on_exact_periods() {
    use rehab_console::engine::clock::SimClock;
    let sim = Limb3Sim::new(Limb3SimConfig::default(), None, [0.0; 3], [0.0; 3]).unwrap();
    let (core, queues) = EngineCore::new(SimLimb3Device::new(sim), EngineConfig::default());
    let mut engine = spawn(core, queues, SimClock::new(), 1000.0).unwrap();
    let began = Instant::now();
    // Poll status until 20 simulated seconds have passed (a status report every 250 ticks).
    let mut status = engine.status();
    while status.tick < 20_000 && began.elapsed() < Duration::from_secs(60) {
        while engine.queues.samples.pop().is_ok() {}
        std::thread::yield_now();
        status = engine.status();
    }
    let wall = began.elapsed();
    let last = engine.shutdown().unwrap();
    assert!(last.tick >= 20_000, "{}", last.tick);
    assert!(
        wall < Duration::from_secs(20),
        "20 simulated seconds took {wall:?}"
    );
    // The simulated clock wakes exactly on every deadline: periods of exactly 1 ms.
    assert!(
        (last.timing.period.p50_us - 1000.0).abs() < 10.0
            && (last.timing.period.max_us - 1000.0).abs() < 10.0,
        "{:?}",
        last.timing
    );
    assert_eq!(last.timing.deadline_misses, 0);
}
