//! The limb robot's STM32F4 board: encoders, load cells and joint torques.

use std::time::Duration;

use serde::{Deserialize, Serialize};

use super::{counts_from_zero, open_port, BoardLink, SerialConfig, SerialError};
use crate::device::protocol::{Limb3SensorFrame, Message};
use crate::device::{
    Actuation, Device, DeviceError, DeviceHealth, DeviceKind, Limb3Sensors, Reading,
};

/// Turns the board's integers into SI units: part of the device profile.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Limb3Calibration {
    /// Output encoder counts per joint revolution (Table 2).
    pub counts_per_rev: [f64; 3],
    /// Newtons per ADC count, per cell and axis.
    pub load_cell_n_per_count: [[f64; 2]; 3],
    /// ADC reading at zero force, per cell and axis.
    pub load_cell_zero_counts: [[i32; 2]; 3],
}

impl Default for Limb3Calibration {
    fn default() -> Self {
        // A 24-bit ADC spanning each cell's full scale (10 / 5 / 5 kg) over +-2^23 counts.
        let span = |kg: f64| kg * crate::model::STANDARD_GRAVITY / 8_388_608.0;
        Self {
            counts_per_rev: [160_000.0, 920_200.0, 920_200.0],
            load_cell_n_per_count: [[span(10.0); 2], [span(5.0); 2], [span(5.0); 2]],
            load_cell_zero_counts: [[0; 2]; 3],
        }
    }
}

impl Limb3Calibration {
    pub fn to_sensors(&self, f: &Limb3SensorFrame, time_s: f64) -> Limb3Sensors {
        let mut s = Limb3Sensors {
            time_s,
            ..Default::default()
        };
        for j in 0..3 {
            s.angle_rad[j] =
                f64::from(f.encoder_counts[j]) * std::f64::consts::TAU / self.counts_per_rev[j];
            for axis in 0..2 {
                let raw = counts_from_zero(
                    f.load_cell_raw[2 * j + axis],
                    self.load_cell_zero_counts[j][axis],
                );
                s.cuff_force_n[j][axis] = raw * self.load_cell_n_per_count[j][axis];
            }
        }
        s
    }

    /// The inverse, for the board emulator.
    pub fn to_counts(
        &self,
        angle_rad: &[f64; 3],
        cuff_force_n: &[[f64; 2]; 3],
    ) -> ([i32; 3], [i32; 6]) {
        let mut counts = [0; 3];
        let mut raw = [0; 6];
        for j in 0..3 {
            counts[j] =
                (angle_rad[j] / std::f64::consts::TAU * self.counts_per_rev[j]).round() as i32;
            for axis in 0..2 {
                let c =
                    (cuff_force_n[j][axis] / self.load_cell_n_per_count[j][axis]).round() as i32;
                raw[2 * j + axis] = c
                    .clamp(-8_388_608, 8_388_607)
                    .saturating_add(self.load_cell_zero_counts[j][axis]);
            }
        }
        (counts, raw)
    }
}

pub struct SerialLimb3Device {
    calibration: Limb3Calibration,
    link: BoardLink<Limb3SensorFrame>,
}

impl SerialLimb3Device {
    pub fn open(config: SerialConfig) -> Result<Self, SerialError> {
        let port = open_port(&config.path, config.baud)?;
        Self::with_port(config, port)
    }

    /// Drives an already open port (the emulator's pseudo-terminal in tests).
    pub fn with_port(
        config: SerialConfig,
        port: Box<dyn serialport::SerialPort>,
    ) -> Result<Self, SerialError> {
        Ok(Self {
            calibration: config.calibration,
            link: BoardLink::with_port(&config, port)?,
        })
    }

    /// Waits until the board has sent its first frame (before the engine starts ticking).
    pub fn wait_until_ready(&mut self, timeout: Duration) -> bool {
        self.link.wait_until_ready(timeout)
    }

    /// Command frames the I/O thread could not take (it is behind).
    pub fn commands_dropped(&self) -> u64 {
        self.link.commands_dropped
    }
}

impl Device for SerialLimb3Device {
    fn kind(&self) -> DeviceKind {
        DeviceKind::Limb3
    }

    fn read(&mut self) -> Result<Reading, DeviceError> {
        let (frame, time_s) = self.link.poll()?;
        Ok(Reading::Limb3(self.calibration.to_sensors(&frame, time_s)))
    }

    fn write(&mut self, actuation: &Actuation, _dt: f64) -> Result<(), DeviceError> {
        let message = match actuation {
            Actuation::Off => Message::Limb3Torque {
                torque_mnm: [0; 3],
                enable: false,
            },
            // Float-to-integer casts saturate (NaN gives 0): out-of-range torques clamp.
            Actuation::Limb3Torque { torque_nm } => Message::Limb3Torque {
                torque_mnm: torque_nm.map(|t| (t * 1000.0).round() as i16),
                enable: true,
            },
            Actuation::BwsTorque { .. } | Actuation::BwsSpeed { .. } => {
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
    }
}
