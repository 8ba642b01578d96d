//! Simulated devices. Fixed-step integration with seeded randomness: the same inputs give
//! bit-identical outputs.

pub mod bws;
pub mod device;
pub mod disturbance;
pub mod integrator;
pub mod limb3;
pub mod servo;
