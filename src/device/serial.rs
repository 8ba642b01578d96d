//! The limb robot's controller board over a serial line, behind the [`Device`] trait.
//!
//! A dedicated I/O thread (`rehab-serial`) owns the port: it decodes what arrives and writes
//! what the engine queued, and hands both over through lock-free queues, so the engine's tick
//! never blocks on the port. Link faults (silence, a corrupt, lost or out-of-order frame, a
//! board restart, a closed port) are found in `read`, latched, and reported as
//! [`DeviceError`]s; only [`Device::reset`] (the therapist's explicit reset) clears them.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

use serde::{Deserialize, Serialize};

use super::protocol::{encode, Decoder, Frame, Limb3SensorFrame, Message, MAX_FRAME};
use super::{Actuation, Device, DeviceError, DeviceHealth, DeviceKind, Limb3Sensors, Reading};

/// Status bit the board sets after a restart (docs/protocol.md).
pub const STATUS_RESTARTED: u16 = 1 << 6;
/// Status bits that are faults (watchdog, temperature, current, encoder, ADC, restart).
pub const STATUS_FAULTS: u16 = 0b0111_1110;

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
                let raw = f.load_cell_raw[2 * j + axis] - self.load_cell_zero_counts[j][axis];
                s.cuff_force_n[j][axis] = f64::from(raw) * self.load_cell_n_per_count[j][axis];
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
                raw[2 * j + axis] =
                    c.clamp(-8_388_608, 8_388_607) + self.load_cell_zero_counts[j][axis];
            }
        }
        (counts, raw)
    }
}

/// How to reach the board. Omitted fields take the defaults of [`SerialConfig::new`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SerialConfig {
    pub path: String,
    pub baud: u32,
    pub calibration: Limb3Calibration,
    /// Engine ticks without a new frame before the link counts as silent.
    pub silent_after_ticks: u32,
    /// The board releases its drives when no command arrives for this long.
    pub board_watchdog_ms: u16,
}

impl Default for SerialConfig {
    fn default() -> Self {
        Self::new("")
    }
}

impl SerialConfig {
    pub fn new(path: impl Into<String>) -> Self {
        Self {
            path: path.into(),
            baud: 921_600,
            calibration: Limb3Calibration::default(),
            // The board's clock and ours drift against each other: on the emulated link
            // (pty, free-running 1 kHz board) 5000 ticks saw 128 ticks with no new frame,
            // 6 runs of two, none of three. Three is the first count that is a fault.
            silent_after_ticks: 3,
            board_watchdog_ms: 50,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum SerialError {
    #[error("opening {path}: {source}")]
    Open {
        path: String,
        source: serialport::Error,
    },
    #[error("starting the serial I/O thread: {0}")]
    Thread(#[from] std::io::Error),
}

/// What the I/O thread reports.
#[derive(Clone, Copy, Debug)]
enum RxEvent {
    Frame(Frame),
    Corrupt,
    Closed,
}

type Outgoing = ([u8; MAX_FRAME], usize);

pub struct SerialLimb3Device {
    config: SerialConfig,
    rx: rtrb::Consumer<RxEvent>,
    tx: rtrb::Producer<Outgoing>,
    running: Arc<AtomicBool>,
    io: Option<JoinHandle<()>>,
    latest: Option<Limb3SensorFrame>,
    expected_sequence: Option<u16>,
    ticks_without_frame: u32,
    fault: Option<DeviceError>,
    /// A sequence gap seen (expected, got, reads since): loss unless it fills by next read.
    gap: Option<(u16, u16, u32)>,
    board_flags: u16,
    sequence_out: u16,
    /// The board clock unwrapped past its 32-bit wrap (71 minutes).
    board_time: (u32, u64),
    /// Command frames the I/O thread could not take (it is behind).
    pub commands_dropped: u64,
}

impl SerialLimb3Device {
    pub fn open(config: SerialConfig) -> Result<Self, SerialError> {
        let port = serialport::new(&config.path, config.baud)
            .timeout(Duration::from_millis(1))
            .open()
            .map_err(|source| SerialError::Open {
                path: config.path.clone(),
                source,
            })?;
        Self::with_port(config, port)
    }

    /// Drives an already open port (the emulator's pseudo-terminal in tests).
    pub fn with_port(
        config: SerialConfig,
        mut port: Box<dyn serialport::SerialPort>,
    ) -> Result<Self, SerialError> {
        let (mut rx_in, rx) = rtrb::RingBuffer::new(256);
        let (tx, mut tx_out) = rtrb::RingBuffer::<Outgoing>::new(64);
        let running = Arc::new(AtomicBool::new(true));
        let flag = Arc::clone(&running);
        let io = std::thread::Builder::new()
            .name("rehab-serial".into())
            .spawn(move || {
                // Part of the real-time path: a late read is a late sensor frame.
                let _ = crate::engine::runtime::become_realtime();
                let mut decoder = Decoder::new();
                let mut buf = [0u8; 512];
                while flag.load(Ordering::Acquire) {
                    while let Ok((frame, len)) = tx_out.pop() {
                        if port.write_all(&frame[..len]).is_err() {
                            let _ = rx_in.push(RxEvent::Closed);
                            return;
                        }
                    }
                    match port.read(&mut buf) {
                        Ok(0) => {
                            let _ = rx_in.push(RxEvent::Closed);
                            return;
                        }
                        Ok(n) => decoder.feed(&buf[..n], |f| {
                            let _ = rx_in.push(match f {
                                Ok(frame) => RxEvent::Frame(frame),
                                Err(_) => RxEvent::Corrupt,
                            });
                        }),
                        Err(e)
                            if e.kind() == std::io::ErrorKind::TimedOut
                                || e.kind() == std::io::ErrorKind::WouldBlock => {}
                        Err(_) => {
                            let _ = rx_in.push(RxEvent::Closed);
                            return;
                        }
                    }
                }
            })?;
        let mut device = Self {
            config,
            rx,
            tx,
            running,
            io: Some(io),
            latest: None,
            expected_sequence: None,
            ticks_without_frame: 0,
            fault: None,
            gap: None,
            board_flags: 0,
            sequence_out: 0,
            board_time: (0, 0),
            commands_dropped: 0,
        };
        let watchdog_ms = device.config.board_watchdog_ms;
        device.send(&Message::Config {
            sample_period_us: 1000,
            watchdog_ms,
        });
        Ok(device)
    }

    /// Waits until the board has sent its first frame (before the engine starts ticking).
    pub fn wait_until_ready(&mut self, timeout: Duration) -> bool {
        let began = std::time::Instant::now();
        while began.elapsed() < timeout {
            while let Ok(event) = self.rx.pop() {
                if let RxEvent::Frame(f) = event {
                    self.accept(f);
                }
            }
            if self.latest.is_some() {
                self.ticks_without_frame = 0;
                return true;
            }
            std::thread::sleep(Duration::from_micros(200));
        }
        false
    }

    fn send(&mut self, message: &Message) {
        let mut frame = [0u8; MAX_FRAME];
        let len = encode(self.sequence_out, message, &mut frame);
        self.sequence_out = self.sequence_out.wrapping_add(1);
        if self.tx.push((frame, len)).is_err() {
            self.commands_dropped += 1;
        }
    }

    fn latch(&mut self, error: DeviceError) {
        self.fault.get_or_insert(error);
    }

    fn accept(&mut self, frame: Frame) {
        let Message::Limb3Sensors(sensors) = frame.message else {
            return;
        };
        if let Some(expected) = self.expected_sequence {
            if frame.sequence != expected {
                // A restart shows as the sequence starting again (with the restart flag);
                // behind us (within half the sequence space) is a late frame; ahead is a gap
                // that is loss unless the missing frame turns up by the next read. A flag
                // without a break only means the board has not yet seen our configuration.
                let behind = expected.wrapping_sub(frame.sequence) < 0x8000;
                if frame.sequence == 0 || sensors.status_flags & STATUS_RESTARTED != 0 {
                    self.latch(DeviceError::DeviceRestarted);
                } else if behind {
                    let (gap_from, gap_to) =
                        self.gap.map_or((frame.sequence, expected), |g| (g.0, g.1));
                    self.latch(DeviceError::OutOfOrder {
                        expected: gap_from,
                        got: gap_to,
                    });
                    // A late frame is older than what we hold: keep the newer reading.
                    return;
                } else {
                    self.gap.get_or_insert((expected, frame.sequence, 0));
                }
            }
        }
        self.expected_sequence = Some(frame.sequence.wrapping_add(1));
        let (last, total) = self.board_time;
        let advanced = total + u64::from(sensors.board_time_us.wrapping_sub(last));
        self.board_time = (
            sensors.board_time_us,
            if self.latest.is_some() {
                advanced
            } else {
                u64::from(sensors.board_time_us)
            },
        );
        self.board_flags = sensors.status_flags;
        self.latest = Some(sensors);
        self.ticks_without_frame = 0;
    }
}

impl Device for SerialLimb3Device {
    fn kind(&self) -> DeviceKind {
        DeviceKind::Limb3
    }

    fn read(&mut self) -> Result<Reading, DeviceError> {
        self.ticks_without_frame += 1;
        while let Ok(event) = self.rx.pop() {
            match event {
                RxEvent::Frame(f) => self.accept(f),
                RxEvent::Corrupt => self.latch(DeviceError::CorruptFrame),
                RxEvent::Closed => self.latch(DeviceError::LinkLost),
            }
        }
        if let Some((expected, got, reads)) = self.gap {
            if reads >= 1 {
                self.latch(DeviceError::LostFrames { expected, got });
                self.gap = None;
            } else {
                self.gap = Some((expected, got, reads + 1));
            }
        }
        if self.ticks_without_frame > self.config.silent_after_ticks {
            self.latch(DeviceError::Silent {
                ticks: self.ticks_without_frame,
            });
        }
        if let Some(e) = self.fault {
            return Err(e);
        }
        match &self.latest {
            Some(f) => Ok(Reading::Limb3(
                self.config
                    .calibration
                    .to_sensors(f, self.board_time.1 as f64 * 1e-6),
            )),
            // Nothing yet: the board has not spoken since we opened the port.
            None => Err(DeviceError::Silent {
                ticks: self.ticks_without_frame,
            }),
        }
    }

    fn write(&mut self, actuation: &Actuation, _dt: f64) -> Result<(), DeviceError> {
        let message = match actuation {
            Actuation::Off => Message::Limb3Torque {
                torque_mnm: [0; 3],
                enable: false,
            },
            Actuation::Limb3Torque { torque_nm } => Message::Limb3Torque {
                torque_mnm: torque_nm.map(|t| {
                    (t * 1000.0)
                        .round()
                        .clamp(f64::from(i16::MIN), f64::from(i16::MAX)) as i16
                }),
                enable: true,
            },
            Actuation::BwsTorque { .. } => return Err(DeviceError::WrongActuation),
        };
        self.send(&message);
        Ok(())
    }

    fn health(&self) -> DeviceHealth {
        // A restart is a link event, judged in `accept` (a fresh board reports it until it
        // has been configured).
        DeviceHealth {
            fault_flags: u32::from(self.board_flags & STATUS_FAULTS & !STATUS_RESTARTED),
        }
    }

    fn reset(&mut self) {
        // Forget the old link state; a board that restarted is re-configured.
        self.fault = None;
        self.gap = None;
        self.expected_sequence = None;
        self.ticks_without_frame = 0;
        self.board_flags = 0;
        let watchdog_ms = self.config.board_watchdog_ms;
        self.send(&Message::Config {
            sample_period_us: 1000,
            watchdog_ms,
        });
    }
}

impl Drop for SerialLimb3Device {
    fn drop(&mut self) {
        self.running.store(false, Ordering::Release);
        if let Some(t) = self.io.take() {
            let _ = t.join();
        }
    }
}
