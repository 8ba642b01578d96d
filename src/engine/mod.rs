//! The real-time side: `core` is one tick (modes, supervisor, queues), `runtime` the thread
//! that runs it on a deadline schedule, `clock` the injected time, `timing` the per-tick
//! histograms, `mode` the state machine, `supervisor` the safety checks, `bench` the
//! real-time benchmark, `host` the async side's keeper of a running engine.

pub mod bench;
pub mod clock;
pub mod core;
#[cfg(feature = "server")]
pub mod host;
pub mod mode;
pub mod recording;
pub mod runtime;
pub mod supervisor;
pub mod timing;
