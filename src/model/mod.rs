//! Plant dynamics. Pure functions of state and parameters: no I/O, no allocation per call.

pub mod bws;
pub mod friction;
pub mod limb3;

/// Standard gravity used by both seeds (m/s^2).
pub const STANDARD_GRAVITY: f64 = 9.81;
