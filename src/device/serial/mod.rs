//! The robot's controller boards over a serial line, behind the [`Device`] trait: the limb's
//! (`limb3`) and the BWS unit's servo interface (`bws`), sharing one link.
//!
//! A dedicated I/O thread (`rehab-serial`) owns the port: it decodes what arrives and writes
//! what the engine queued, and hands both over through lock-free queues, so the engine's tick
//! never blocks on the port. Link faults (silence, a corrupt, lost or out-of-order frame, a
//! board restart, a closed port) are found when the engine reads, latched, and reported as
//! [`DeviceError`]s; only [`Device::reset`] (the therapist's explicit reset) clears them.

mod bws;
mod limb3;

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

use serde::{Deserialize, Serialize};

use super::protocol::{
    encode, BwsSensorFrame, Decoder, Frame, Limb3SensorFrame, Message, MAX_FRAME,
};
use super::{DeviceError, DeviceHealth};

pub use bws::{BwsCalibration, SerialBwsDevice};
pub use limb3::{Limb3Calibration, SerialLimb3Device};

/// Status bit the board sets after a restart (docs/protocol.md).
pub const STATUS_RESTARTED: u16 = 1 << 6;
/// Status bit the board sets while its command watchdog has expired.
pub const STATUS_WATCHDOG: u16 = 1 << 1;
/// Status bits that are faults (watchdog, temperature, current, encoder, ADC, restart).
pub const STATUS_FAULTS: u16 = 0b0111_1110;

/// How to reach a board, and how its integers become SI units (`calibration`). Omitted
/// fields take the defaults of [`LinkConfig::new`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct LinkConfig<C> {
    pub path: String,
    pub baud: u32,
    pub calibration: C,
    /// Engine ticks without a new frame before the link counts as silent.
    pub silent_after_ticks: u32,
    /// The board releases its drives when no command arrives for this long.
    pub board_watchdog_ms: u16,
}

/// The limb board's link.
pub type SerialConfig = LinkConfig<Limb3Calibration>;
/// The BWS unit's link.
pub type SerialBwsConfig = LinkConfig<BwsCalibration>;

impl<C: Default> Default for LinkConfig<C> {
    fn default() -> Self {
        Self::new("")
    }
}

impl<C: Default> LinkConfig<C> {
    pub fn new(path: impl Into<String>) -> Self {
        Self {
            path: path.into(),
            baud: 921_600,
            calibration: C::default(),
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

/// A board's sensor frame, whichever board it is.
pub trait SensorMessage: Copy + Send + 'static {
    fn from_message(message: Message) -> Option<Self>;
    fn board_time_us(&self) -> u32;
    fn status_flags(&self) -> u16;
}

impl SensorMessage for Limb3SensorFrame {
    fn from_message(message: Message) -> Option<Self> {
        match message {
            Message::Limb3Sensors(f) => Some(f),
            _ => None,
        }
    }
    fn board_time_us(&self) -> u32 {
        self.board_time_us
    }
    fn status_flags(&self) -> u16 {
        self.status_flags
    }
}

impl SensorMessage for BwsSensorFrame {
    fn from_message(message: Message) -> Option<Self> {
        match message {
            Message::BwsSensors(f) => Some(f),
            _ => None,
        }
    }
    fn board_time_us(&self) -> u32 {
        self.board_time_us
    }
    fn status_flags(&self) -> u16 {
        self.status_flags
    }
}

/// What the I/O thread reports.
#[derive(Clone, Copy, Debug)]
enum RxEvent {
    Frame(Frame),
    Corrupt,
    Closed,
}

type Outgoing = ([u8; MAX_FRAME], usize);

/// One board's link: the I/O thread, the sequence bookkeeping and the latched fault.
pub struct BoardLink<S> {
    silent_after_ticks: u32,
    board_watchdog_ms: u16,
    rx: rtrb::Consumer<RxEvent>,
    tx: rtrb::Producer<Outgoing>,
    running: Arc<AtomicBool>,
    io: Option<JoinHandle<()>>,
    latest: Option<S>,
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

/// Opens the port a profile names.
fn open_port(path: &str, baud: u32) -> Result<Box<dyn serialport::SerialPort>, SerialError> {
    let port = serialport::new(path, baud)
        .timeout(Duration::from_millis(1))
        .open()
        .map_err(|source| SerialError::Open {
            path: path.to_owned(),
            source,
        })?;
    Ok(port)
}

impl<S: SensorMessage> BoardLink<S> {
    /// Starts the I/O thread on an open port and configures the board.
    pub fn with_port<C>(
        config: &LinkConfig<C>,
        mut port: Box<dyn serialport::SerialPort>,
    ) -> Result<Self, SerialError> {
        // Without what the board sent before: frames buffered while nobody listened are
        // stale, and the gap after them would read as lost frames.
        port.clear(serialport::ClearBuffer::Input)
            .map_err(|e| SerialError::Thread(e.into()))?;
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
        let mut link = Self {
            silent_after_ticks: config.silent_after_ticks,
            board_watchdog_ms: config.board_watchdog_ms,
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
        link.configure();
        Ok(link)
    }

    fn configure(&mut self) {
        let watchdog_ms = self.board_watchdog_ms;
        self.send(&Message::Config {
            sample_period_us: 1000,
            watchdog_ms,
        });
    }

    /// Waits (before the engine starts ticking) until the board has taken our configuration:
    /// a frame without the restart and watchdog flags, which any board that has been waiting
    /// for a PC shows. False if nothing came at all; a board that keeps other fault flags
    /// counts as ready, and the engine's first tick reports them.
    pub fn wait_until_ready(&mut self, timeout: Duration) -> bool {
        let began = std::time::Instant::now();
        loop {
            while let Ok(event) = self.rx.pop() {
                if let RxEvent::Frame(f) = event {
                    self.accept(f);
                }
            }
            let configured = self
                .latest
                .is_some_and(|f| f.status_flags() & (STATUS_RESTARTED | STATUS_WATCHDOG) == 0);
            if configured || began.elapsed() >= timeout {
                self.ticks_without_frame = 0;
                return self.latest.is_some();
            }
            std::thread::sleep(Duration::from_micros(200));
        }
    }

    /// Queues a frame for the I/O thread; never blocks.
    pub fn send(&mut self, message: &Message) {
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
        let Some(sensors) = S::from_message(frame.message) else {
            return;
        };
        if let Some(expected) = self.expected_sequence {
            if frame.sequence != expected {
                // A restart shows as the sequence starting again (with the restart flag);
                // behind us (within half the sequence space) is a late frame; ahead is a gap
                // that is loss unless the missing frame turns up by the next read. A flag
                // without a break only means the board has not yet seen our configuration.
                let behind = expected.wrapping_sub(frame.sequence) < 0x8000;
                if frame.sequence == 0 || sensors.status_flags() & STATUS_RESTARTED != 0 {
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
        let advanced = total + u64::from(sensors.board_time_us().wrapping_sub(last));
        self.board_time = (
            sensors.board_time_us(),
            if self.latest.is_some() {
                advanced
            } else {
                u64::from(sensors.board_time_us())
            },
        );
        self.board_flags = sensors.status_flags();
        self.latest = Some(sensors);
        self.ticks_without_frame = 0;
    }

    /// Once per engine read: takes what arrived and judges the link. Returns the latest
    /// frame with its board time in seconds, or the latched fault.
    pub fn poll(&mut self) -> Result<(S, f64), DeviceError> {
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
        if self.ticks_without_frame > self.silent_after_ticks {
            self.latch(DeviceError::Silent {
                ticks: self.ticks_without_frame,
            });
        }
        if let Some(e) = self.fault {
            return Err(e);
        }
        match self.latest {
            Some(f) => Ok((f, self.board_time.1 as f64 * 1e-6)),
            // Nothing yet: the board has not spoken since we opened the port.
            None => Err(DeviceError::Silent {
                ticks: self.ticks_without_frame,
            }),
        }
    }

    pub fn health(&self) -> DeviceHealth {
        // A restart is a link event, judged in `accept` (a fresh board reports it until it
        // has been configured).
        DeviceHealth {
            fault_flags: u32::from(self.board_flags & STATUS_FAULTS & !STATUS_RESTARTED),
        }
    }

    /// Forgets the old link state; a board that restarted is re-configured.
    pub fn reset(&mut self) {
        self.fault = None;
        self.gap = None;
        self.expected_sequence = None;
        self.ticks_without_frame = 0;
        self.board_flags = 0;
        self.configure();
    }
}

impl<S> Drop for BoardLink<S> {
    fn drop(&mut self) {
        self.running.store(false, Ordering::Release);
        if let Some(t) = self.io.take() {
            let _ = t.join();
        }
    }
}

/// A raw reading less its zero, without overflow whatever a faulty board sends.
fn counts_from_zero(raw: i32, zero: i32) -> f64 {
    (i64::from(raw) - i64::from(zero)) as f64
}
