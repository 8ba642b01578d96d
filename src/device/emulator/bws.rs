//! The BWS unit's servo interface: a set speed in, the drive's speed loop closing the torque on
//! the simulated unit, encoder, LVDT, rope load cell and drive speed out.

use super::BoardPlant;
use crate::device::protocol::Message;
use crate::device::serial::BwsCalibration;
use crate::device::sim::bws::BwsSim;
use crate::device::sim::servo::SpeedServo;

pub struct BwsBoard {
    pub sim: BwsSim,
    servo: SpeedServo,
    calibration: BwsCalibration,
    /// The patient's share of weight on the harness, `F` of eq. (1).
    load_n: f64,
    set_speed_rad_per_s: f64,
}

impl BwsBoard {
    pub fn new(sim: BwsSim, servo: SpeedServo, calibration: BwsCalibration, load_n: f64) -> Self {
        Self {
            sim,
            servo,
            calibration,
            load_n,
            set_speed_rad_per_s: 0.0,
        }
    }
}

impl BoardPlant for BwsBoard {
    fn command(&mut self, message: &Message) -> Option<bool> {
        match message {
            Message::BwsSpeed {
                speed_mrad_per_s,
                enable,
            } => {
                self.set_speed_rad_per_s = f64::from(*speed_mrad_per_s) * 1e-3;
                Some(*enable)
            }
            _ => None,
        }
    }

    fn clear_command(&mut self) {
        self.set_speed_rad_per_s = 0.0;
    }

    fn advance(&mut self, drives_on: bool, dt: f64) {
        let set_speed = drives_on.then_some(self.set_speed_rad_per_s);
        self.servo.drive(&mut self.sim, set_speed, self.load_n, dt);
    }

    fn time_s(&self) -> f64 {
        self.sim.time_s()
    }

    fn sensors(&mut self, status_flags: u16) -> Message {
        let s = self.sim.sense();
        let mut frame = self.calibration.to_frame(&s.state(), s.support_force_n);
        frame.board_time_us = (self.sim.time_s() * 1e6).round() as u64 as u32;
        frame.status_flags = status_flags;
        Message::BwsSensors(frame)
    }
}
