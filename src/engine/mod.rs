//! The real-time side. This session lands its pure building blocks: the injected clock, tick
//! timing histograms, the mode state machine and the safety supervisor; the thread that
//! ties them to a device through lock-free queues is the next step of issue 3.

pub mod clock;
pub mod core;
pub mod mode;
pub mod supervisor;
pub mod timing;
