//! Controllers, trajectories and tracking metrics. Pure: no I/O, no allocation per step.

pub mod bws;
pub mod gait;
pub mod limb3;
pub mod metrics;
pub mod signals;
pub mod spline;
pub mod trajectory;
pub mod velocity;
