//! The engine's thread: one named thread that owns the device and ticks the core at a fixed
//! rate on a deadline schedule, and the handle the async side keeps. The two share only
//! lock-free queues and one atomic flag.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

use serde::Serialize;

use super::clock::Clock;
use super::core::{DropCounters, EngineCore, EngineQueues};
use super::mode::Mode;
use super::timing::{TickTiming, TimingError, TimingSummary};
use crate::device::Device;

/// Ticks between two status reports (4 per second at 1 kHz).
pub const STATUS_EVERY_TICKS: u64 = 250;

/// What the engine says about itself, a few times per second.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct EngineStatus {
    pub tick: u64,
    pub mode: Option<Mode>,
    pub timing: TimingSummary,
    pub dropped: DropCounters,
    /// Whether the loop runs under the real-time FIFO scheduler (needs root or
    /// CAP_SYS_NICE; without it the loop runs, with more jitter).
    pub realtime: bool,
}

#[derive(Debug, thiserror::Error)]
pub enum EngineError {
    #[error(transparent)]
    Timing(#[from] TimingError),
    #[error("could not start the engine thread: {0}")]
    Spawn(#[from] std::io::Error),
    #[error("the engine thread panicked")]
    Panicked,
}

/// The async side's end of a running engine.
pub struct EngineHandle {
    pub queues: EngineQueues,
    status: rtrb::Consumer<EngineStatus>,
    latest: EngineStatus,
    running: Arc<AtomicBool>,
    thread: Option<JoinHandle<EngineStatus>>,
}

impl EngineHandle {
    /// The newest status report (reports arrive a few times per second).
    pub fn status(&mut self) -> EngineStatus {
        while let Ok(s) = self.status.pop() {
            self.latest = s;
        }
        self.latest
    }

    /// Stops the loop and returns its final status.
    pub fn shutdown(mut self) -> Result<EngineStatus, EngineError> {
        self.running.store(false, Ordering::Release);
        match self.thread.take() {
            Some(t) => t.join().map_err(|_| EngineError::Panicked),
            None => Ok(self.latest),
        }
    }
}

impl Drop for EngineHandle {
    fn drop(&mut self) {
        self.running.store(false, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Starts the loop on its own thread, `rehab-engine`.
pub fn spawn<D, C>(
    mut core: EngineCore<D>,
    queues: EngineQueues,
    mut clock: C,
    tick_hz: f64,
) -> Result<EngineHandle, EngineError>
where
    D: Device + 'static,
    C: Clock + 'static,
{
    let period = Duration::from_secs_f64(1.0 / tick_hz);
    let mut timing = TickTiming::new(period)?;
    let (mut status_tx, status_rx) = rtrb::RingBuffer::new(8);
    let running = Arc::new(AtomicBool::new(true));
    let flag = Arc::clone(&running);
    let thread = std::thread::Builder::new()
        .name("rehab-engine".into())
        .spawn(move || {
            let realtime = clock.wants_realtime_priority() && become_realtime();
            let mut deadline = clock.now();
            let report = |core: &EngineCore<D>, timing: &TickTiming| EngineStatus {
                tick: core.tick_count(),
                mode: Some(core.mode()),
                timing: timing.summary(),
                dropped: core.drops(),
                realtime,
            };
            while flag.load(Ordering::Acquire) {
                deadline += period;
                let start = clock.wait_until(deadline);
                core.tick();
                let end = clock.now();
                timing.record(start, end);
                if end > deadline + period {
                    // Overran by more than a period: start afresh rather than burst to catch up.
                    deadline = end;
                }
                if core.tick_count() % STATUS_EVERY_TICKS == 0 {
                    // A full status queue means nobody is reading; the next report will do.
                    let _ = status_tx.push(report(&core, &timing));
                }
            }
            report(&core, &timing)
        })?;
    Ok(EngineHandle {
        queues,
        status: status_rx,
        latest: EngineStatus::default(),
        running,
        thread: Some(thread),
    })
}

/// Moves the calling thread to SCHED_FIFO at the top priority. The loop sleeps most of each
/// period, and the kernel's real-time throttling keeps 5 % of every second for the rest.
#[cfg(target_os = "linux")]
pub fn become_realtime() -> bool {
    use thread_priority::unix::{
        set_thread_priority_and_policy, thread_native_id, RealtimeThreadSchedulePolicy,
        ThreadSchedulePolicy,
    };
    set_thread_priority_and_policy(
        thread_native_id(),
        thread_priority::ThreadPriority::Max,
        ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo),
    )
    .is_ok()
}

#[cfg(not(target_os = "linux"))]
pub fn become_realtime() -> bool {
    false
}
