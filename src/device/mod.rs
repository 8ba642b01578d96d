//! Devices: what the controller reads and what it commands. `sim` integrates `model` and
//! produces the readings real hardware would give (quantised encoders, noisy saturating load
//! cells, saturating drives). The engine drives any [`Device`] without knowing which.

pub mod emulator;
pub mod profile;
pub use rehab_board_protocol as protocol;
pub mod serial;
pub mod sim;

use serde::{Deserialize, Serialize};

pub use crate::engine::mode::DeviceKind;

/// One reading, of whichever device this is.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
#[serde(rename_all = "snake_case", tag = "device")]
pub enum Reading {
    Limb3(Limb3Sensors),
    Bws(BwsSensors),
}

/// What the engine asks the device to do until the next write.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum Actuation {
    /// Drives off: no torque (the limb's gearboxes and friction hold what they can).
    Off,
    Limb3Torque {
        torque_nm: [f64; 3],
    },
    BwsTorque {
        motor_torque_nm: f64,
        support_force_n: f64,
    },
    /// A BWS unit whose servo drive runs in speed mode: the drive closes the torque loop.
    BwsSpeed {
        set_speed_rad_per_s: f64,
        support_force_n: f64,
    },
}

/// How a BWS unit takes its motor command.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum BwsDrive {
    /// Torque from the PC's law at the law's own rate (the seed's simulation).
    #[default]
    Torque,
    /// A set speed to a servo drive in speed mode (the seed's hardware).
    Speed,
}

/// Device failures, `Copy` so the real-time loop can carry them without allocating.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, thiserror::Error)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum DeviceError {
    #[error("the link to the device is lost (cable pulled or port closed)")]
    LinkLost,
    #[error("the device sent nothing for {ticks} ticks")]
    Silent { ticks: u32 },
    #[error("a frame from the device failed its CRC")]
    CorruptFrame,
    #[error("frames from the device were lost (expected {expected}, got {got})")]
    LostFrames { expected: u16, got: u16 },
    #[error("a frame from the device arrived out of order (expected {expected}, got {got})")]
    OutOfOrder { expected: u16, got: u16 },
    #[error("the device restarted")]
    DeviceRestarted,
    #[error("the device reported fault flags {flags:#x}")]
    Fault { flags: u32 },
    #[error("this actuation does not fit this device")]
    WrongActuation,
}

/// A device the engine can drive: simulated or hardware.
pub trait Device: Send {
    fn kind(&self) -> DeviceKind;
    /// What a BWS unit's motor takes (ignored for the limb).
    fn bws_drive(&self) -> BwsDrive {
        BwsDrive::Torque
    }
    /// The latest reading.
    fn read(&mut self) -> Result<Reading, DeviceError>;
    /// Applies `actuation` for the next `dt` seconds (a simulator integrates over them).
    fn write(&mut self, actuation: &Actuation, dt: f64) -> Result<(), DeviceError>;
    /// The device's own view of its health (board status flags, drive faults).
    fn health(&self) -> DeviceHealth {
        DeviceHealth::default()
    }
    /// Clears a latched link fault after the therapist's explicit reset.
    fn reset(&mut self) {}
    /// The engine entered `mode`. Hardware ignores it; a simulator may act on it (its
    /// therapist's hand takes hold of the limb for Training). Called on mode changes only,
    /// never per tick.
    fn mode_changed(&mut self, _mode: &crate::engine::mode::Mode) {}
}

/// Fault flags a device reports; zero is healthy.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct DeviceHealth {
    pub fault_flags: u32,
}

/// What each fault bit of a board's status flags means (`docs/protocol.md`).
const FAULT_BITS: [(u32, &str); 5] = [
    (
        1 << 1,
        "its command watchdog expired and released the drives",
    ),
    (1 << 2, "over-temperature"),
    (1 << 3, "over-current"),
    (1 << 4, "an encoder fault"),
    (1 << 5, "a load-cell ADC fault"),
];

impl DeviceHealth {
    pub fn is_ok(&self) -> bool {
        self.fault_flags == 0
    }

    /// The faults set, in words, e.g. "over-temperature, over-current".
    pub fn describe(&self) -> String {
        let named = FAULT_BITS
            .iter()
            .filter(|(bit, _)| self.fault_flags & bit != 0)
            .map(|(_, words)| *words);
        let unnamed = self.fault_flags & !FAULT_BITS.iter().fold(0, |all, (bit, _)| all | bit);
        let mut words: Vec<String> = named.map(str::to_owned).collect();
        if unnamed != 0 {
            words.push(format!("flags {unnamed:#06x}"));
        }
        words.join(", ")
    }
}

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
