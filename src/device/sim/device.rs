//! The simulators behind the [`Device`] trait, as the engine sees them.

use super::bws::BwsSim;
use super::limb3::Limb3Sim;
use crate::device::{Actuation, Device, DeviceError, DeviceKind, Reading};

/// The simulated limb robot as a device.
pub struct SimLimb3Device {
    sim: Limb3Sim,
    /// The simulated therapist's hands hold the limb only while the engine trains, as a
    /// therapist's would (see `Limb3Sim::engage_hands`).
    hand_follows_training: bool,
}

impl SimLimb3Device {
    pub fn new(sim: Limb3Sim) -> Self {
        Self {
            sim,
            hand_follows_training: false,
        }
    }

    /// A device whose guiding hands take hold when Training starts and let go when it ends.
    pub fn with_hand_in_training(mut sim: Limb3Sim) -> Self {
        sim.engage_hands(false);
        Self {
            sim,
            hand_follows_training: true,
        }
    }

    pub fn sim(&self) -> &Limb3Sim {
        &self.sim
    }
}

impl Device for SimLimb3Device {
    fn kind(&self) -> DeviceKind {
        DeviceKind::Limb3
    }

    fn read(&mut self) -> Result<Reading, DeviceError> {
        Ok(Reading::Limb3(self.sim.sense()))
    }

    fn mode_changed(&mut self, mode: &crate::engine::mode::Mode) {
        if self.hand_follows_training {
            let training = matches!(mode, crate::engine::mode::Mode::Training { .. });
            self.sim.engage_hands(training);
        }
    }

    fn write(&mut self, actuation: &Actuation, dt: f64) -> Result<(), DeviceError> {
        let torque = match actuation {
            Actuation::Off => [0.0; 3],
            Actuation::Limb3Torque { torque_nm } => *torque_nm,
            Actuation::BwsTorque { .. } => return Err(DeviceError::WrongActuation),
        };
        self.sim.step(torque, dt);
        Ok(())
    }
}

/// The simulated BWS unit as a device.
pub struct SimBwsDevice {
    sim: BwsSim,
    support_force_n: f64,
}

impl SimBwsDevice {
    pub fn new(sim: BwsSim) -> Self {
        Self {
            sim,
            support_force_n: 0.0,
        }
    }

    pub fn sim(&self) -> &BwsSim {
        &self.sim
    }
}

impl Device for SimBwsDevice {
    fn kind(&self) -> DeviceKind {
        DeviceKind::Bws
    }

    fn read(&mut self) -> Result<Reading, DeviceError> {
        Ok(Reading::Bws(self.sim.sense()))
    }

    fn write(&mut self, actuation: &Actuation, dt: f64) -> Result<(), DeviceError> {
        let motor = match actuation {
            // The patient's weight stays on the harness; only the motor goes slack.
            Actuation::Off => 0.0,
            Actuation::BwsTorque {
                motor_torque_nm,
                support_force_n,
            } => {
                self.support_force_n = *support_force_n;
                *motor_torque_nm
            }
            Actuation::Limb3Torque { .. } => return Err(DeviceError::WrongActuation),
        };
        self.sim.step(motor, self.support_force_n, dt);
        Ok(())
    }
}
