//! rehab-console: models, controllers and simulators for a 3-DOF lower-limb rehabilitation robot
//! (PFFC, Gam et al. 2024) and a series-elastic body-weight-support unit (Gembalczyk et al. 2021).
//!
//! The layers depend downwards only: `scenario` runs `control` against `device::sim`, which
//! integrates `model`. `model` and `control` are pure: no I/O, no allocation per step.

#[cfg(feature = "server")]
pub mod api;
pub mod cli;
pub mod control;
pub mod device;
pub mod engine;
pub mod model;
pub mod scenario;
#[cfg(feature = "server")]
pub mod server;
#[cfg(feature = "server")]
pub mod store;
#[cfg(feature = "server")]
pub mod telemetry;
