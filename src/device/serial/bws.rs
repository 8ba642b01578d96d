//! The BWS unit's servo interface: motor encoder, LVDT on the chair, rope load cell, and the
//! servo drive in speed mode (the seed's hardware). The chair's speed is not measured; it is
//! the LVDT's filtered derivative, the motor's speed is the drive's own.

use std::f64::consts::TAU;
use std::time::Duration;

use serde::{Deserialize, Serialize};

use super::{counts_from_zero, open_port, BoardLink, SerialBwsConfig, SerialError};
use crate::control::velocity::FilteredDerivative;
use crate::device::protocol::{BwsSensorFrame, Message};
use crate::device::{
    Actuation, BwsDrive, BwsSensors, Device, DeviceError, DeviceHealth, DeviceKind, Reading,
};
use crate::model::bws::BwsState;

/// Turns the board's integers into SI units: part of the device profile.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct BwsCalibration {
    /// Motor encoder counts per motor revolution.
    pub motor_counts_per_rev: f64,
    /// Metres per LVDT count.
    pub lvdt_m_per_count: f64,
    /// LVDT count with the chair at its zero.
    pub lvdt_zero_counts: i32,
    /// Newtons per rope load-cell count.
    pub load_cell_n_per_count: f64,
    /// Load-cell count with the rope slack.
    pub load_cell_zero_counts: i32,
    /// Corner of the chair-speed estimate, Hz.
    pub chair_speed_cutoff_hz: f64,
    /// The drive's speed limit: set speeds are clamped to it, rad/s.
    pub max_speed_rad_per_s: f64,
}

impl Default for BwsCalibration {
    fn default() -> Self {
        // A 17-bit motor encoder, a 1 um LVDT conditioner, a 10 mN load-cell count. The
        // patterns need up to 190 rad/s at the motor (x_d' / c); the drive allows twice that.
        Self {
            motor_counts_per_rev: 131_072.0,
            lvdt_m_per_count: 1e-6,
            lvdt_zero_counts: 0,
            load_cell_n_per_count: 0.01,
            load_cell_zero_counts: 0,
            chair_speed_cutoff_hz: 200.0,
            max_speed_rad_per_s: 400.0,
        }
    }
}

impl BwsCalibration {
    pub fn motor_angle_rad(&self, counts: i32) -> f64 {
        f64::from(counts) * TAU / self.motor_counts_per_rev
    }

    pub fn chair_position_m(&self, lvdt_raw: i32) -> f64 {
        counts_from_zero(lvdt_raw, self.lvdt_zero_counts) * self.lvdt_m_per_count
    }

    pub fn rope_force_n(&self, load_cell_raw: i32) -> f64 {
        counts_from_zero(load_cell_raw, self.load_cell_zero_counts) * self.load_cell_n_per_count
    }

    /// The inverse, for the board emulator: what the board would send for this state.
    /// Float-to-integer casts saturate, as a converter's range does.
    pub fn to_frame(&self, state: &BwsState, rope_force_n: f64) -> BwsSensorFrame {
        BwsSensorFrame {
            motor_counts: (state.phi_rad / TAU * self.motor_counts_per_rev).round() as i32,
            lvdt_raw: ((state.x_m / self.lvdt_m_per_count).round() as i32)
                .saturating_add(self.lvdt_zero_counts),
            load_cell_raw: ((rope_force_n / self.load_cell_n_per_count).round() as i32)
                .saturating_add(self.load_cell_zero_counts),
            servo_speed_mrad_per_s: (state.phi_rad_per_s * 1000.0).round() as i32,
            ..Default::default()
        }
    }
}

pub struct SerialBwsDevice {
    calibration: BwsCalibration,
    link: BoardLink<BwsSensorFrame>,
    chair_speed: FilteredDerivative<1>,
    /// Board time of the frame the chair speed was last updated from.
    speed_time_s: Option<f64>,
}

impl SerialBwsDevice {
    pub fn open(config: SerialBwsConfig) -> Result<Self, SerialError> {
        let port = open_port(&config.path, config.baud)?;
        Self::with_port(config, port)
    }

    /// Drives an already open port (the emulator's pseudo-terminal in tests).
    pub fn with_port(
        config: SerialBwsConfig,
        port: Box<dyn serialport::SerialPort>,
    ) -> Result<Self, SerialError> {
        Ok(Self {
            calibration: config.calibration,
            link: BoardLink::with_port(&config, port)?,
            chair_speed: FilteredDerivative::new(config.calibration.chair_speed_cutoff_hz),
            speed_time_s: None,
        })
    }

    /// Waits until the board has sent its first frame (before the engine starts ticking).
    pub fn wait_until_ready(&mut self, timeout: Duration) -> bool {
        self.link.wait_until_ready(timeout)
    }
}

impl Device for SerialBwsDevice {
    fn kind(&self) -> DeviceKind {
        DeviceKind::Bws
    }

    fn bws_drive(&self) -> BwsDrive {
        BwsDrive::Speed
    }

    fn read(&mut self) -> Result<Reading, DeviceError> {
        let (frame, time_s) = self.link.poll()?;
        let c = &self.calibration;
        let x_m = c.chair_position_m(frame.lvdt_raw);
        // Differentiate once per new frame, over the board's own sample interval.
        if self.speed_time_s != Some(time_s) {
            let dt = self.speed_time_s.map_or(0.0, |t| time_s - t);
            self.chair_speed.update([x_m], dt);
            self.speed_time_s = Some(time_s);
        }
        Ok(Reading::Bws(BwsSensors {
            time_s,
            phi_rad: c.motor_angle_rad(frame.motor_counts),
            phi_rad_per_s: f64::from(frame.servo_speed_mrad_per_s) * 1e-3,
            x_m,
            x_m_per_s: self.chair_speed.value()[0],
            support_force_n: c.rope_force_n(frame.load_cell_raw),
        }))
    }

    fn write(&mut self, actuation: &Actuation, _dt: f64) -> Result<(), DeviceError> {
        let message = match actuation {
            Actuation::Off => Message::BwsSpeed {
                speed_mrad_per_s: 0,
                enable: false,
            },
            Actuation::BwsSpeed {
                set_speed_rad_per_s,
                ..
            } => {
                let limit = self.calibration.max_speed_rad_per_s;
                Message::BwsSpeed {
                    // NaN casts to 0: a broken command stops the motor.
                    speed_mrad_per_s: (set_speed_rad_per_s.clamp(-limit, limit) * 1000.0).round()
                        as i32,
                    enable: true,
                }
            }
            Actuation::Limb3Torque { .. } | Actuation::BwsTorque { .. } => {
                return Err(DeviceError::WrongActuation)
            }
        };
        self.link.send(&message);
        Ok(())
    }

    fn health(&self) -> DeviceHealth {
        self.link.health()
    }

    fn reset(&mut self) {
        self.link.reset();
        self.chair_speed = FilteredDerivative::new(self.calibration.chair_speed_cutoff_hz);
        self.speed_time_s = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn calibration_round_trips_within_one_count() {
        let c = BwsCalibration {
            lvdt_zero_counts: 1234,
            load_cell_zero_counts: -56,
            ..Default::default()
        };
        let state = BwsState {
            phi_rad: -7.79,
            phi_rad_per_s: 123.456,
            x_m: 0.0123,
            x_m_per_s: 0.0,
        };
        let f = c.to_frame(&state, 612.3);
        let count_rad = TAU / c.motor_counts_per_rev;
        assert!((c.motor_angle_rad(f.motor_counts) - state.phi_rad).abs() <= count_rad / 2.0);
        assert!((c.chair_position_m(f.lvdt_raw) - state.x_m).abs() <= c.lvdt_m_per_count / 2.0);
        assert!((c.rope_force_n(f.load_cell_raw) - 612.3).abs() <= c.load_cell_n_per_count / 2.0);
        assert_eq!(f.servo_speed_mrad_per_s, 123_456);
        // Out of the converter's range, the counts saturate instead of wrapping.
        let far = c.to_frame(&BwsState { x_m: 1e9, ..state }, -1e12);
        assert_eq!((far.lvdt_raw, far.load_cell_raw), (i32::MAX, i32::MIN));
    }
}
