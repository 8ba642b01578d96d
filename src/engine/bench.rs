//! `rehab-console bench engine`: the real loop in real time on the simulated limb replaying
//! the gait with PFFC, once on a quiet machine and once with the other core busy with a CPU
//! hog and an allocation-heavy thread. Prints what the loop measured about itself.

use std::hint::black_box;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use serde::Serialize;

use super::clock::RealClock;
use super::core::{EngineCommand, EngineConfig, EngineCore};
use super::mode::{JointMask, Request};
use super::runtime::{spawn, EngineError, EngineStatus};
use crate::control::trajectory::Limb3Trajectory;
use crate::device::sim::device::SimLimb3Device;
use crate::device::sim::limb3::{Limb3Sim, Limb3SimConfig, SimError};

#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    #[error(transparent)]
    Engine(#[from] EngineError),
    #[error(transparent)]
    Sim(#[from] SimError),
    #[error("the engine's command queue is full")]
    CommandQueueFull,
    #[error("could not start a load thread: {0}")]
    Thread(#[from] std::io::Error),
}

#[derive(Clone, Copy, Debug, Serialize)]
pub struct BenchRun {
    pub load: &'static str,
    pub status: EngineStatus,
    pub samples_received: u64,
}

/// Runs the loop for `seconds` with and without load on the other core; the clock sleeps
/// until `spin` before each deadline and busy-waits the rest.
pub fn run(seconds: f64, spin: Duration) -> Result<[BenchRun; 2], BenchError> {
    Ok([once(seconds, spin, false)?, once(seconds, spin, true)?])
}

fn once(seconds: f64, spin: Duration, loaded: bool) -> Result<BenchRun, BenchError> {
    let config = EngineConfig::default();
    let trajectory = Limb3Trajectory::gait(4.0, 0.6, seconds + 10.0);
    let start = trajectory.setpoint(0.0);
    let sim = Limb3Sim::new(Limb3SimConfig::default(), None, start.q, start.qd)?;
    let (core, mut queues) = EngineCore::new(SimLimb3Device::new(sim), config);
    let push = |q: &mut rtrb::Producer<EngineCommand>, c| {
        q.push(c).map_err(|_| BenchError::CommandQueueFull)
    };
    push(
        &mut queues.commands,
        EngineCommand::LoadTrajectory(Box::new(trajectory)),
    )?;
    push(
        &mut queues.commands,
        EngineCommand::Request(Request::StartRun {
            joints: JointMask::ALL,
        }),
    )?;

    let stop = Arc::new(AtomicBool::new(false));
    let mut noise = Vec::new();
    if loaded {
        let hog = Arc::clone(&stop);
        noise.push(
            std::thread::Builder::new()
                .name("bench-cpu-hog".into())
                .spawn(move || {
                    let mut x = 0u64;
                    while !hog.load(Ordering::Relaxed) {
                        x = black_box(x.wrapping_mul(6364136223846793005).wrapping_add(1));
                    }
                })?,
        );
        let churn = Arc::clone(&stop);
        noise.push(
            std::thread::Builder::new()
                .name("bench-alloc-churn".into())
                .spawn(move || {
                    let mut keep: Vec<Vec<u8>> = Vec::with_capacity(1024);
                    let mut i = 0usize;
                    while !churn.load(Ordering::Relaxed) {
                        let size = 64 + (i * 7919) % 65_536;
                        if keep.len() == 1024 {
                            keep.swap_remove(i % 1024);
                        }
                        keep.push(black_box(vec![i as u8; size]));
                        i += 1;
                    }
                })?,
        );
    }

    let mut handle = spawn(core, queues, RealClock::with_spin(spin), config.tick_hz)?;
    let began = Instant::now();
    let mut received = 0u64;
    while began.elapsed() < Duration::from_secs_f64(seconds) {
        // The consumer a recorder would be: drain, beat, sleep a little.
        while handle.queues.samples.pop().is_ok() {
            received += 1;
        }
        while handle.queues.events.pop().is_ok() {}
        let _ = handle.queues.commands.push(EngineCommand::Heartbeat);
        std::thread::sleep(Duration::from_millis(20));
    }
    let status = handle.shutdown()?;
    stop.store(true, Ordering::Relaxed);
    for t in noise {
        let _ = t.join();
    }
    Ok(BenchRun {
        load: if loaded {
            "cpu hog + allocation churn"
        } else {
            "idle"
        },
        status,
        samples_received: received,
    })
}
