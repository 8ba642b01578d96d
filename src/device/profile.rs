//! Which device the engine drives: chosen per device profile, simulated or hardware, behind
//! the same [`Device`] trait.

use serde::{Deserialize, Serialize};

use super::serial::{
    SerialBwsConfig, SerialBwsDevice, SerialConfig, SerialError, SerialLimb3Device,
};
use super::sim::bws::{BwsSim, BwsSimConfig};
use super::sim::device::{SimBwsDevice, SimLimb3Device};
use super::sim::disturbance::DisturbanceSpec;
use super::sim::limb3::{Limb3Sim, Limb3SimConfig, SimError};
use super::sim::servo::{SpeedServo, SpeedServoConfig};
use super::{Actuation, Device, DeviceError, DeviceHealth, DeviceKind, Reading};
use crate::control::trajectory::Limb3Trajectory;
use crate::model::bws::BwsState;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum DeviceProfile {
    /// The simulated limb robot, starting at rest at `start_rad`.
    SimLimb3 {
        sim: Box<Limb3SimConfig>,
        start_rad: [f64; 3],
        /// A simulated therapist who guides the limb along a gait while it trains, so the
        /// Training workflow can be tried without hardware.
        #[serde(default)]
        therapist: Option<SimulatedTherapist>,
    },
    /// The simulated BWS unit: torque straight from the law (the seed's simulation), or with
    /// `speed_servo` behind a servo drive in speed mode, as the hardware is.
    SimBws {
        sim: BwsSimConfig,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        speed_servo: Option<SpeedServoConfig>,
    },
    /// The limb robot's board on a serial port.
    SerialLimb3 { serial: SerialConfig },
    /// The BWS unit's servo interface on a serial port (its drive in speed mode).
    SerialBws { serial: SerialBwsConfig },
}

/// The simulated therapist's hands: springs at the cuffs toward a gait, capped in force.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SimulatedTherapist {
    pub gait_period_s: f64,
    /// Share of a normal gait's joint excursions.
    pub gait_scale: f64,
    pub stiffness_n_per_m: f64,
    pub damping_ns_per_m: f64,
    pub max_force_n: f64,
}

impl Default for SimulatedTherapist {
    fn default() -> Self {
        // As in the engine's Training tests: firm enough to move the back-drivable limb
        // along the gait, capped where a hand would give.
        Self {
            gait_period_s: 4.0,
            gait_scale: 0.6,
            stiffness_n_per_m: 400.0,
            damping_ns_per_m: 10.0,
            max_force_n: 30.0,
        }
    }
}

/// The therapist's gait goes on far longer than any Training.
const THERAPIST_HOURS: f64 = 3600.0;

impl DeviceProfile {
    /// The simulated limb at rest, outstretched, with a simulated therapist.
    pub fn default_sim_limb3() -> Self {
        Self::SimLimb3 {
            sim: Box::default(),
            start_rad: [0.0; 3],
            therapist: Some(SimulatedTherapist::default()),
        }
    }
}

/// How long a board may take to send its first frame after the port opens.
const READY_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(2);

#[derive(Debug, thiserror::Error)]
pub enum ProfileError {
    #[error(transparent)]
    Sim(#[from] SimError),
    #[error(transparent)]
    Serial(#[from] SerialError),
    #[error("the board on {path} sent no frame within 2 s of opening the port")]
    NotResponding { path: String },
}

impl DeviceProfile {
    /// A board's link tolerates this many ticks without a new frame; the engine's staleness
    /// check must tolerate as many, or it would stop first for the same gap.
    pub fn silent_after_ticks(&self) -> Option<u32> {
        match self {
            Self::SerialLimb3 { serial } => Some(serial.silent_after_ticks),
            Self::SerialBws { serial } => Some(serial.silent_after_ticks),
            Self::SimLimb3 { .. } | Self::SimBws { .. } => None,
        }
    }

    pub fn open(&self) -> Result<Box<dyn Device>, ProfileError> {
        Ok(match self {
            Self::SimLimb3 {
                sim,
                start_rad,
                therapist: None,
            } => Box::new(SimLimb3Device::new(Limb3Sim::new(
                (**sim).clone(),
                None,
                *start_rad,
                [0.0; 3],
            )?)),
            Self::SimLimb3 {
                sim,
                start_rad,
                therapist: Some(t),
            } => {
                let mut config = (**sim).clone();
                config.disturbances.push(DisturbanceSpec::GuidingHand {
                    links: [true; 3],
                    stiffness_n_per_m: t.stiffness_n_per_m,
                    damping_ns_per_m: t.damping_ns_per_m,
                    max_force_n: t.max_force_n,
                    start_s: f64::INFINITY,
                });
                let motion = Limb3Trajectory::gait(t.gait_period_s, t.gait_scale, THERAPIST_HOURS);
                Box::new(SimLimb3Device::with_hand_in_training(Limb3Sim::new(
                    config,
                    Some(&motion),
                    *start_rad,
                    [0.0; 3],
                )?))
            }
            Self::SimBws {
                sim,
                speed_servo: None,
            } => Box::new(SimBwsDevice::new(BwsSim::new(*sim, BwsState::default()))),
            Self::SimBws {
                sim,
                speed_servo: Some(servo),
            } => Box::new(SimBwsDevice::with_speed_servo(
                BwsSim::new(*sim, BwsState::default()),
                SpeedServo::new(*servo, sim.plant.inertia_kgm2),
            )),
            // The engine must not start on a board that has not spoken: its first tick would
            // be a protective stop for silence.
            Self::SerialLimb3 { serial } => {
                let mut device = SerialLimb3Device::open(serial.clone())?;
                if !device.wait_until_ready(READY_TIMEOUT) {
                    return Err(ProfileError::NotResponding {
                        path: serial.path.clone(),
                    });
                }
                Box::new(device)
            }
            Self::SerialBws { serial } => {
                let mut device = SerialBwsDevice::open(serial.clone())?;
                if !device.wait_until_ready(READY_TIMEOUT) {
                    return Err(ProfileError::NotResponding {
                        path: serial.path.clone(),
                    });
                }
                Box::new(device)
            }
        })
    }
}

impl Device for Box<dyn Device> {
    fn kind(&self) -> DeviceKind {
        (**self).kind()
    }
    fn bws_drive(&self) -> super::BwsDrive {
        (**self).bws_drive()
    }
    fn read(&mut self) -> Result<Reading, DeviceError> {
        (**self).read()
    }
    fn write(&mut self, actuation: &Actuation, dt: f64) -> Result<(), DeviceError> {
        (**self).write(actuation, dt)
    }
    fn health(&self) -> DeviceHealth {
        (**self).health()
    }
    fn reset(&mut self) {
        (**self).reset()
    }
    fn mode_changed(&mut self, mode: &crate::engine::mode::Mode) {
        (**self).mode_changed(mode)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn profiles_round_trip_as_json_and_open_the_right_device() {
        let profiles = [
            DeviceProfile::SimLimb3 {
                sim: Box::default(),
                start_rad: [0.1, 0.0, 0.0],
                therapist: None,
            },
            DeviceProfile::default_sim_limb3(),
            DeviceProfile::SimBws {
                sim: BwsSimConfig::default(),
                speed_servo: None,
            },
            DeviceProfile::SimBws {
                sim: BwsSimConfig::default(),
                speed_servo: Some(SpeedServoConfig::default()),
            },
        ];
        for p in &profiles {
            let json = serde_json::to_string(p).unwrap();
            let back: DeviceProfile = serde_json::from_str(&json).unwrap();
            assert_eq!(&back, p);
        }
        let mut limb = profiles[0].open().unwrap();
        assert_eq!(limb.kind(), DeviceKind::Limb3);
        let Ok(Reading::Limb3(r)) = limb.read() else {
            panic!("limb reading")
        };
        assert!((r.angle_rad[0] - 0.1).abs() < 1e-4);
        assert_eq!(profiles[1].open().unwrap().kind(), DeviceKind::Limb3);
        assert_eq!(profiles[2].open().unwrap().kind(), DeviceKind::Bws);
        assert_eq!(
            profiles[2].open().unwrap().bws_drive(),
            super::super::BwsDrive::Torque
        );
        assert_eq!(
            profiles[3].open().unwrap().bws_drive(),
            super::super::BwsDrive::Speed
        );
        // An old profile without the servo field still reads.
        let old: DeviceProfile = serde_json::from_str(r#"{"kind": "sim_bws", "sim": {}}"#).unwrap();
        assert_eq!(old, profiles[2]);
        let bws_board = DeviceProfile::SerialBws {
            serial: SerialBwsConfig::new("/dev/no-such-bws-board"),
        };
        assert!(matches!(
            bws_board.open(),
            Err(ProfileError::Serial(SerialError::Open { .. }))
        ));
        let missing = DeviceProfile::SerialLimb3 {
            serial: SerialConfig::new("/dev/no-such-board"),
        };
        assert!(matches!(
            missing.open(),
            Err(ProfileError::Serial(SerialError::Open { .. }))
        ));
    }
}
