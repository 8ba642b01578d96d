//! Live telemetry: frames of engine samples to WebSocket clients (`ws`, built by `frame`),
//! and to the Rerun viewer, live and per session (`rerun_log`).

pub mod bench;
pub mod frame;
pub mod rerun_log;
pub mod ws;
