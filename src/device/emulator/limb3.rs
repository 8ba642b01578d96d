//! The limb's board: joint torques in, encoders, load cells and motor currents out.

use super::BoardPlant;
use crate::device::protocol::{Limb3SensorFrame, Message};
use crate::device::serial::Limb3Calibration;
use crate::device::sim::limb3::Limb3Sim;

pub struct Limb3Board {
    pub sim: Limb3Sim,
    calibration: Limb3Calibration,
    torque_nm: [f64; 3],
    applied_nm: [f64; 3],
}

impl Limb3Board {
    pub fn new(sim: Limb3Sim, calibration: Limb3Calibration) -> Self {
        Self {
            sim,
            calibration,
            torque_nm: [0.0; 3],
            applied_nm: [0.0; 3],
        }
    }
}

impl BoardPlant for Limb3Board {
    fn command(&mut self, message: &Message) -> Option<bool> {
        match message {
            Message::Limb3Torque { torque_mnm, enable } => {
                self.torque_nm = torque_mnm.map(|t| f64::from(t) / 1000.0);
                Some(*enable)
            }
            _ => None,
        }
    }

    fn clear_command(&mut self) {
        self.torque_nm = [0.0; 3];
    }

    fn advance(&mut self, drives_on: bool, dt: f64) {
        self.applied_nm = if drives_on { self.torque_nm } else { [0.0; 3] };
        self.sim.step(self.applied_nm, dt);
    }

    fn time_s(&self) -> f64 {
        self.sim.time_s()
    }

    fn sensors(&mut self, status_flags: u16) -> Message {
        let s = self.sim.sense();
        let (encoder_counts, load_cell_raw) =
            self.calibration.to_counts(&s.angle_rad, &s.cuff_force_n);
        Message::Limb3Sensors(Limb3SensorFrame {
            // The board stamps frames with its sample clock, which is the plant's.
            board_time_us: (self.sim.time_s() * 1e6).round() as u64 as u32,
            encoder_counts,
            load_cell_raw,
            // A 1 A per N m drive constant, for the current channel.
            motor_current_ma: self.applied_nm.map(|t| (t * 1000.0).round() as i16),
            status_flags,
        })
    }
}
