//! The simulators behind the [`Device`] trait, as the engine sees them.

use super::bws::BwsSim;
use super::limb3::Limb3Sim;
use super::servo::SpeedServo;
use crate::device::{Actuation, BwsDrive, Device, DeviceError, DeviceKind, Reading};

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
            Actuation::BwsTorque { .. } | Actuation::BwsSpeed { .. } => {
                return Err(DeviceError::WrongActuation)
            }
        };
        self.sim.step(torque, dt);
        Ok(())
    }
}

/// The simulated BWS unit as a device: torque straight to the plant, or (with `servo`) a
/// speed-mode servo drive in between, as the hardware has.
pub struct SimBwsDevice {
    sim: BwsSim,
    servo: Option<SpeedServo>,
    support_force_n: f64,
}

impl SimBwsDevice {
    pub fn new(sim: BwsSim) -> Self {
        Self {
            sim,
            servo: None,
            support_force_n: 0.0,
        }
    }

    /// The unit behind a speed-mode servo drive.
    pub fn with_speed_servo(sim: BwsSim, servo: SpeedServo) -> Self {
        Self {
            servo: Some(servo),
            ..Self::new(sim)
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

    fn bws_drive(&self) -> BwsDrive {
        if self.servo.is_some() {
            BwsDrive::Speed
        } else {
            BwsDrive::Torque
        }
    }

    fn read(&mut self) -> Result<Reading, DeviceError> {
        Ok(Reading::Bws(self.sim.sense()))
    }

    fn write(&mut self, actuation: &Actuation, dt: f64) -> Result<(), DeviceError> {
        match (actuation, self.servo.as_mut()) {
            // The patient's weight stays on the harness; only the motor goes slack.
            (Actuation::Off, Some(servo)) => {
                servo.drive(&mut self.sim, None, self.support_force_n, dt);
            }
            (Actuation::Off, None) => self.sim.step(0.0, self.support_force_n, dt),
            (
                Actuation::BwsTorque {
                    motor_torque_nm,
                    support_force_n,
                },
                None,
            ) => {
                self.support_force_n = *support_force_n;
                self.sim.step(*motor_torque_nm, self.support_force_n, dt);
            }
            (
                Actuation::BwsSpeed {
                    set_speed_rad_per_s,
                    support_force_n,
                },
                Some(servo),
            ) => {
                self.support_force_n = *support_force_n;
                servo.drive(
                    &mut self.sim,
                    Some(*set_speed_rad_per_s),
                    self.support_force_n,
                    dt,
                );
            }
            _ => return Err(DeviceError::WrongActuation),
        }
        Ok(())
    }
}
