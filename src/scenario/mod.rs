//! Offline runs: a controller against a simulated device, faster than real time, with the
//! samples handed to a callback. The CLI's `simulate` and `experiments` are built on these.

pub mod bws;
pub mod experiments;
pub mod files;
pub mod limb3;
