//! Devices: what the controller reads and what it commands. `sim` integrates `model` and
//! produces the readings real hardware would give (quantised encoders, noisy saturating load
//! cells, saturating drives).

pub mod sim;

use serde::{Deserialize, Serialize};

/// One reading of the limb robot's sensors.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Limb3Sensors {
    pub time_s: f64,
    /// Joint angles from the output encoders, quantised to their resolution.
    pub angle_rad: [f64; 3],
    /// Each link's load cell: force on the link at its cuff, in the link's frame
    /// (x along the link, y normal to it), saturated at full scale.
    pub cuff_force_n: [[f64; 2]; 3],
}

/// One reading of the BWS unit's sensors (the seed measures all generalised coordinates).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct BwsSensors {
    pub time_s: f64,
    pub phi_rad: f64,
    pub phi_rad_per_s: f64,
    pub x_m: f64,
    pub x_m_per_s: f64,
    /// Rope force from the load cell.
    pub support_force_n: f64,
}

impl BwsSensors {
    /// The measured generalised coordinates, as the controller takes them.
    pub fn state(&self) -> crate::model::bws::BwsState {
        crate::model::bws::BwsState {
            phi_rad: self.phi_rad,
            phi_rad_per_s: self.phi_rad_per_s,
            x_m: self.x_m,
            x_m_per_s: self.x_m_per_s,
        }
    }
}
