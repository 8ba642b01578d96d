//! The safety supervisor: checks every tick's reading and command before the command reaches
//! the device. It decides only; the engine latches a protective stop and puts the device in
//! its safe state. Everything here is `Copy` and allocation-free.

use serde::{Deserialize, Serialize};

use crate::device::{BwsSensors, Limb3Sensors};

/// Limits from the device profile, narrowed by the patient's.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SafetyLimits {
    pub joint_min_rad: [f64; 3],
    pub joint_max_rad: [f64; 3],
    pub joint_speed_max_rad_per_s: [f64; 3],
    /// Largest drive command allowed (may be below the drives' own limits).
    pub torque_max_nm: [f64; 3],
    /// Largest force at any cuff: a patient pushing this hard ends the movement.
    pub interaction_force_max_n: f64,
    /// Largest |set - actual| angle while replaying a trajectory.
    pub tracking_error_max_rad: f64,
    /// A load cell reading at or beyond this is out of range (saturated or broken).
    pub load_cell_full_scale_n: [f64; 3],
    pub bws_support_force_max_n: f64,
    pub bws_travel_max_m: f64,
    pub bws_motor_torque_max_nm: f64,
    /// Largest `|phi_d - phi|` of a speed-mode drive: a drive that falls this far behind its
    /// set speed cannot follow it (saturated, undersized or failing), and the cascade left
    /// running would wind up. Normal sessions stay within milliradians; the limit leaves room
    /// for the tens of milliseconds this VM sometimes pauses a board's emulator while the
    /// motor runs at 100 rad/s (2.4 rad seen). A dedicated machine could use 0.5.
    pub bws_following_error_max_rad: f64,
    /// Readings whose device time has not moved for this many ticks are stale.
    pub stale_ticks: u32,
    /// Load cells that repeat the same bits for this many ticks are frozen (a live cell
    /// always shows some noise).
    pub frozen_ticks: u32,
}

impl Default for SafetyLimits {
    fn default() -> Self {
        Self {
            joint_min_rad: [-1.4, -2.0, -1.0],
            joint_max_rad: [1.4, 0.3, 1.0],
            joint_speed_max_rad_per_s: [3.0, 4.0, 5.0],
            torque_max_nm: [15.0, 8.0, 4.0],
            interaction_force_max_n: 40.0,
            tracking_error_max_rad: 0.2,
            load_cell_full_scale_n: [98.1, 49.05, 49.05],
            bws_support_force_max_n: 750.0,
            bws_travel_max_m: 0.05,
            bws_motor_torque_max_nm: 5.0,
            bws_following_error_max_rad: 5.0,
            stale_ticks: 2,
            frozen_ticks: 50,
        }
    }
}

impl SafetyLimits {
    /// The stricter of two sets of limits, e.g. the device profile's and a patient's: the
    /// narrower range, the lower speed, torque and force, the shorter tolerances.
    pub fn narrowed_by(&self, other: &Self) -> Self {
        let min3 =
            |a: [f64; 3], b: [f64; 3]| -> [f64; 3] { std::array::from_fn(|j| a[j].min(b[j])) };
        let max3 =
            |a: [f64; 3], b: [f64; 3]| -> [f64; 3] { std::array::from_fn(|j| a[j].max(b[j])) };
        Self {
            joint_min_rad: max3(self.joint_min_rad, other.joint_min_rad),
            joint_max_rad: min3(self.joint_max_rad, other.joint_max_rad),
            joint_speed_max_rad_per_s: min3(
                self.joint_speed_max_rad_per_s,
                other.joint_speed_max_rad_per_s,
            ),
            torque_max_nm: min3(self.torque_max_nm, other.torque_max_nm),
            interaction_force_max_n: self
                .interaction_force_max_n
                .min(other.interaction_force_max_n),
            tracking_error_max_rad: self
                .tracking_error_max_rad
                .min(other.tracking_error_max_rad),
            load_cell_full_scale_n: min3(self.load_cell_full_scale_n, other.load_cell_full_scale_n),
            bws_support_force_max_n: self
                .bws_support_force_max_n
                .min(other.bws_support_force_max_n),
            bws_travel_max_m: self.bws_travel_max_m.min(other.bws_travel_max_m),
            bws_motor_torque_max_nm: self
                .bws_motor_torque_max_nm
                .min(other.bws_motor_torque_max_nm),
            bws_following_error_max_rad: self
                .bws_following_error_max_rad
                .min(other.bws_following_error_max_rad),
            stale_ticks: self.stale_ticks.min(other.stale_ticks),
            frozen_ticks: self.frozen_ticks.min(other.frozen_ticks),
        }
    }
}

/// Why a protective stop happened. Copy, no strings: it is built inside the tick.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum StopCause {
    EStop,
    JointLimit {
        joint: usize,
        angle_rad: f64,
    },
    SpeedLimit {
        joint: usize,
        speed_rad_per_s: f64,
    },
    TorqueLimit {
        joint: usize,
        torque_nm: f64,
    },
    InteractionForce {
        cuff: usize,
        force_n: f64,
    },
    TrackingError {
        joint: usize,
        error_rad: f64,
    },
    SensorNotFinite,
    SensorStale,
    LoadCellFrozen {
        cuff: usize,
    },
    LoadCellOutOfRange {
        cuff: usize,
        force_n: f64,
    },
    DeviceFault,
    /// The device's board set fault bits in its status (`DeviceHealth::fault_flags`).
    BoardFault {
        flags: u32,
    },
    /// The device or its link failed; the error says how.
    Device {
        error: crate::device::DeviceError,
    },
    BwsSupportForce {
        force_n: f64,
    },
    BwsTravel {
        x_m: f64,
    },
    BwsMotorTorque {
        torque_nm: f64,
    },
    BwsFollowingError {
        error_rad: f64,
    },
}

impl StopCause {
    /// The plain words with the numbers that tripped it, e.g. "a joint left its allowed
    /// range: knee at 1.32 rad".
    pub fn explain(&self) -> String {
        use crate::model::limb3::JOINT_NAMES;
        let joint = |j: &usize| JOINT_NAMES.get(*j).copied().unwrap_or("joint");
        let cuff = |c: &usize| match c {
            0 => "thigh cuff",
            1 => "shank cuff",
            2 => "foot cuff",
            _ => "cuff",
        };
        let detail = match self {
            Self::JointLimit {
                joint: j,
                angle_rad,
            } => format!("{} at {angle_rad:.2} rad", joint(j)),
            Self::SpeedLimit {
                joint: j,
                speed_rad_per_s,
            } => {
                format!("{} at {speed_rad_per_s:.2} rad/s", joint(j))
            }
            Self::TorqueLimit {
                joint: j,
                torque_nm,
            } => format!("{} asked for {torque_nm:.1} N m", joint(j)),
            Self::InteractionForce { cuff: c, force_n } => format!("{} at {force_n:.1} N", cuff(c)),
            Self::TrackingError {
                joint: j,
                error_rad,
            } => format!("{} {error_rad:.2} rad behind", joint(j)),
            Self::LoadCellFrozen { cuff: c } => cuff(c).to_owned(),
            Self::LoadCellOutOfRange { cuff: c, force_n } => {
                format!("{} at {force_n:.1} N", cuff(c))
            }
            Self::Device { error } => error.to_string(),
            Self::BoardFault { flags } => crate::device::DeviceHealth {
                fault_flags: *flags,
            }
            .describe(),
            Self::BwsSupportForce { force_n } => format!("{force_n:.0} N"),
            Self::BwsTravel { x_m } => format!("{:.1} mm", x_m * 1e3),
            Self::BwsMotorTorque { torque_nm } => format!("{torque_nm:.1} N m"),
            Self::BwsFollowingError { error_rad } => format!("{error_rad:.2} rad behind"),
            Self::EStop | Self::SensorNotFinite | Self::SensorStale | Self::DeviceFault => {
                return self.describe().to_owned()
            }
        };
        format!("{}: {detail}", self.describe())
    }

    /// Plain words for the therapist.
    pub fn describe(&self) -> &'static str {
        match self {
            Self::EStop => "emergency stop pressed",
            Self::JointLimit { .. } => "a joint left its allowed range",
            Self::SpeedLimit { .. } => "a joint moved faster than allowed",
            Self::TorqueLimit { .. } => "a drive was asked for more torque than allowed",
            Self::InteractionForce { .. } => "the patient pushed harder than the force limit",
            Self::TrackingError { .. } => "the limb fell too far behind its trajectory",
            Self::SensorNotFinite => "a sensor returned an invalid number",
            Self::SensorStale => "the device stopped sending fresh readings",
            Self::LoadCellFrozen { .. } => "a load cell stopped changing (frozen)",
            Self::LoadCellOutOfRange { .. } => "a load cell read at or beyond full scale",
            Self::DeviceFault => "the device reported a fault",
            Self::BoardFault { .. } => "the device's board reported a fault",
            Self::Device { .. } => "the link to the device failed",
            Self::BwsSupportForce { .. } => "the support force exceeded its limit",
            Self::BwsTravel { .. } => "the harness travelled beyond its limit",
            Self::BwsMotorTorque { .. } => "the support motor was asked for too much torque",
            Self::BwsFollowingError { .. } => "the support drive could not follow its set speed",
        }
    }
}

/// State the checks need across ticks (stale and frozen detection).
#[derive(Clone, Copy, Debug, Default)]
pub struct Supervisor {
    limits: SafetyLimits,
    last_device_time_s: Option<f64>,
    unchanged_time_ticks: u32,
    last_cells: Option<[[u64; 2]; 3]>,
    unchanged_cell_ticks: [u32; 3],
}

impl Supervisor {
    pub fn new(limits: SafetyLimits) -> Self {
        Self {
            limits,
            ..Default::default()
        }
    }

    pub fn limits(&self) -> &SafetyLimits {
        &self.limits
    }

    /// Forgets stale/frozen history, e.g. after a reset or a reconnect.
    pub fn reset(&mut self) {
        *self = Self::new(self.limits);
    }

    /// Checks a limb reading, its estimated speeds and the command about to be written.
    /// `set_angle_rad` is the trajectory's set angle when one is being tracked.
    pub fn check_limb3(
        &mut self,
        reading: &Limb3Sensors,
        speed_rad_per_s: &[f64; 3],
        command_nm: &[f64; 3],
        set_angle_rad: Option<&[f64; 3]>,
    ) -> Option<StopCause> {
        let l = self.limits;
        let finite = reading
            .angle_rad
            .iter()
            .chain(reading.cuff_force_n.iter().flatten())
            .chain(speed_rad_per_s)
            .all(|v| v.is_finite());
        if !finite || !command_nm.iter().all(|v| v.is_finite()) {
            return Some(StopCause::SensorNotFinite);
        }
        if let Some(cause) = self.check_fresh(reading.time_s) {
            return Some(cause);
        }
        for j in 0..3 {
            let q = reading.angle_rad[j];
            if q < l.joint_min_rad[j] || q > l.joint_max_rad[j] {
                return Some(StopCause::JointLimit {
                    joint: j,
                    angle_rad: q,
                });
            }
            if speed_rad_per_s[j].abs() > l.joint_speed_max_rad_per_s[j] {
                return Some(StopCause::SpeedLimit {
                    joint: j,
                    speed_rad_per_s: speed_rad_per_s[j],
                });
            }
            if command_nm[j].abs() > l.torque_max_nm[j] {
                return Some(StopCause::TorqueLimit {
                    joint: j,
                    torque_nm: command_nm[j],
                });
            }
            if let Some(set) = set_angle_rad {
                let e = set[j] - q;
                if e.abs() > l.tracking_error_max_rad {
                    return Some(StopCause::TrackingError {
                        joint: j,
                        error_rad: e,
                    });
                }
            }
        }
        for (cuff, f) in reading.cuff_force_n.iter().enumerate() {
            let fs = l.load_cell_full_scale_n[cuff];
            if let Some(axis) = f.iter().find(|v| v.abs() >= fs) {
                return Some(StopCause::LoadCellOutOfRange {
                    cuff,
                    force_n: *axis,
                });
            }
            let magnitude = f[0].hypot(f[1]);
            if magnitude > l.interaction_force_max_n {
                return Some(StopCause::InteractionForce {
                    cuff,
                    force_n: magnitude,
                });
            }
        }
        self.check_frozen(&reading.cuff_force_n)
    }

    /// Checks a BWS reading and the motor torque about to be written.
    pub fn check_bws(&mut self, reading: &BwsSensors, motor_torque_nm: f64) -> Option<StopCause> {
        let l = self.limits;
        let values = [
            reading.phi_rad,
            reading.phi_rad_per_s,
            reading.x_m,
            reading.x_m_per_s,
            reading.support_force_n,
            motor_torque_nm,
        ];
        if !values.iter().all(|v| v.is_finite()) {
            return Some(StopCause::SensorNotFinite);
        }
        if reading.support_force_n.abs() > l.bws_support_force_max_n {
            return Some(StopCause::BwsSupportForce {
                force_n: reading.support_force_n,
            });
        }
        if reading.x_m.abs() > l.bws_travel_max_m {
            return Some(StopCause::BwsTravel { x_m: reading.x_m });
        }
        if motor_torque_nm.abs() > l.bws_motor_torque_max_nm {
            return Some(StopCause::BwsMotorTorque {
                torque_nm: motor_torque_nm,
            });
        }
        self.check_fresh(reading.time_s)
    }

    /// A speed-mode drive's following error (the torque check has nothing to see there).
    pub fn check_bws_following(&self, error_rad: f64) -> Option<StopCause> {
        (error_rad.abs() > self.limits.bws_following_error_max_rad)
            .then_some(StopCause::BwsFollowingError { error_rad })
    }

    fn check_fresh(&mut self, device_time_s: f64) -> Option<StopCause> {
        if self.last_device_time_s == Some(device_time_s) {
            self.unchanged_time_ticks += 1;
        } else {
            self.unchanged_time_ticks = 0;
        }
        self.last_device_time_s = Some(device_time_s);
        (self.unchanged_time_ticks >= self.limits.stale_ticks).then_some(StopCause::SensorStale)
    }

    fn check_frozen(&mut self, cells: &[[f64; 2]; 3]) -> Option<StopCause> {
        let bits = cells.map(|c| c.map(f64::to_bits));
        if let Some(last) = self.last_cells {
            for cuff in 0..3 {
                if bits[cuff] == last[cuff] {
                    self.unchanged_cell_ticks[cuff] += 1;
                } else {
                    self.unchanged_cell_ticks[cuff] = 0;
                }
                if self.unchanged_cell_ticks[cuff] >= self.limits.frozen_ticks {
                    return Some(StopCause::LoadCellFrozen { cuff });
                }
            }
        }
        self.last_cells = Some(bits);
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reading(k: u32) -> Limb3Sensors {
        // Load cells carry a little noise, as live ones do.
        let n = f64::from(k % 7) * 1e-3;
        Limb3Sensors {
            time_s: f64::from(k) * 1e-3,
            angle_rad: [0.1, -0.3, 0.2],
            cuff_force_n: [[n, 0.5], [0.0, n], [n, n]],
        }
    }

    #[test]
    fn a_healthy_reading_passes_for_many_ticks() {
        let mut s = Supervisor::new(SafetyLimits::default());
        for k in 0..1000 {
            assert_eq!(
                s.check_limb3(
                    &reading(k),
                    &[0.1; 3],
                    &[1.0, 0.5, 0.1],
                    Some(&[0.1, -0.3, 0.2])
                ),
                None,
                "tick {k}"
            );
        }
    }

    #[test]
    fn each_limit_names_its_cause() {
        let limits = SafetyLimits::default();
        let mut s = Supervisor::new(limits);
        let mut r = reading(1);
        r.angle_rad[1] = 0.35;
        assert_eq!(
            s.check_limb3(&r, &[0.0; 3], &[0.0; 3], None),
            Some(StopCause::JointLimit {
                joint: 1,
                angle_rad: 0.35
            })
        );
        let r = reading(2);
        assert_eq!(
            s.check_limb3(&r, &[0.0, 0.0, 6.0], &[0.0; 3], None),
            Some(StopCause::SpeedLimit {
                joint: 2,
                speed_rad_per_s: 6.0
            })
        );
        let r = reading(3);
        assert_eq!(
            s.check_limb3(&r, &[0.0; 3], &[16.0, 0.0, 0.0], None),
            Some(StopCause::TorqueLimit {
                joint: 0,
                torque_nm: 16.0
            })
        );
        let r = reading(4);
        assert!(matches!(
            s.check_limb3(&r, &[0.0; 3], &[0.0; 3], Some(&[0.1, -0.3, 0.5])),
            Some(StopCause::TrackingError { joint: 2, .. })
        ));
        let mut r = reading(5);
        r.cuff_force_n[0] = [30.0, 30.0];
        assert!(matches!(
            s.check_limb3(&r, &[0.0; 3], &[0.0; 3], None),
            Some(StopCause::InteractionForce { cuff: 0, .. })
        ));
        let mut r = reading(6);
        r.cuff_force_n[1] = [0.0, -49.05];
        assert!(matches!(
            s.check_limb3(&r, &[0.0; 3], &[0.0; 3], None),
            Some(StopCause::LoadCellOutOfRange { cuff: 1, .. })
        ));
        let mut r = reading(7);
        r.angle_rad[0] = f64::NAN;
        assert_eq!(
            s.check_limb3(&r, &[0.0; 3], &[0.0; 3], None),
            Some(StopCause::SensorNotFinite)
        );
    }

    #[test]
    fn stale_and_frozen_readings_are_caught_after_their_tick_counts() {
        let limits = SafetyLimits::default();
        let mut s = Supervisor::new(limits);
        let r = reading(10);
        assert_eq!(s.check_limb3(&r, &[0.0; 3], &[0.0; 3], None), None);
        assert_eq!(s.check_limb3(&r, &[0.0; 3], &[0.0; 3], None), None);
        assert_eq!(
            s.check_limb3(&r, &[0.0; 3], &[0.0; 3], None),
            Some(StopCause::SensorStale)
        );

        let mut s = Supervisor::new(limits);
        let mut first_stop = None;
        for k in 0..200 {
            let mut r = reading(k);
            r.cuff_force_n[2] = [0.25, 0.25];
            if let Some(c) = s.check_limb3(&r, &[0.0; 3], &[0.0; 3], None) {
                first_stop = Some((k, c));
                break;
            }
        }
        assert_eq!(
            first_stop,
            Some((limits.frozen_ticks, StopCause::LoadCellFrozen { cuff: 2 }))
        );
    }

    #[test]
    fn patient_limits_narrow_the_device_profile() {
        let device = SafetyLimits::default();
        let patient = SafetyLimits {
            joint_min_rad: [-0.5, -3.0, -0.2],
            joint_max_rad: [2.0, 0.1, 0.2],
            interaction_force_max_n: 25.0,
            ..device
        };
        let l = device.narrowed_by(&patient);
        assert_eq!(l.joint_min_rad, [-0.5, -2.0, -0.2]);
        assert_eq!(l.joint_max_rad, [1.4, 0.1, 0.2]);
        assert_eq!(l.interaction_force_max_n, 25.0);
        assert_eq!(l, patient.narrowed_by(&device));
    }

    #[test]
    fn bws_limits() {
        let mut s = Supervisor::new(SafetyLimits::default());
        let ok = BwsSensors {
            time_s: 0.001,
            support_force_n: 300.0,
            ..Default::default()
        };
        assert_eq!(s.check_bws(&ok, -0.5), None);
        let heavy = BwsSensors {
            time_s: 0.002,
            support_force_n: 800.0,
            ..ok
        };
        assert_eq!(
            s.check_bws(&heavy, -0.5),
            Some(StopCause::BwsSupportForce { force_n: 800.0 })
        );
        let far = BwsSensors {
            time_s: 0.003,
            x_m: 0.06,
            ..ok
        };
        assert_eq!(
            s.check_bws(&far, -0.5),
            Some(StopCause::BwsTravel { x_m: 0.06 })
        );
        let ok2 = BwsSensors {
            time_s: 0.004,
            ..ok
        };
        assert_eq!(
            s.check_bws(&ok2, 9.0),
            Some(StopCause::BwsMotorTorque { torque_nm: 9.0 })
        );
    }
}
