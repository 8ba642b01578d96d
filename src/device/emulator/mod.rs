//! A board emulator: speaks the board protocol on a serial port (a pseudo-terminal in tests)
//! and runs a simulated plant behind it (the limb's board in `limb3`, the BWS unit's servo
//! interface in `bws`), so the whole hardware path is tested without hardware. Faults are
//! injected on command.

mod bws;
mod limb3;

pub use bws::BwsBoard;
pub use limb3::Limb3Board;

use std::io::{Read, Write};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use serde::Serialize;

use super::protocol::{encode, Decoder, Message, MAX_FRAME};
use super::serial::{STATUS_RESTARTED, STATUS_WATCHDOG};
use crate::engine::clock::{Clock, RealClock};

/// What runs behind the emulated board.
pub trait BoardPlant: Send + 'static {
    /// Takes a command frame; `Some(enable)` if it was this board's drive command (which
    /// feeds the board's watchdog).
    fn command(&mut self, message: &Message) -> Option<bool>;
    /// Forgets the last command (the board restarted).
    fn clear_command(&mut self);
    /// Advances the plant by `dt`, with the drives applying the last command or released.
    fn advance(&mut self, drives_on: bool, dt: f64);
    /// The board's sample clock, which is the plant's.
    fn time_s(&self) -> f64;
    /// The sensor frame for now.
    fn sensors(&mut self, status_flags: u16) -> Message;
}

/// Faults the emulated board can be told to commit.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub enum BoardFault {
    /// Skip sending this many sensor frames (their sequence numbers are lost).
    DropFrames(u32),
    /// Send the next frame with a broken CRC.
    CorruptNext,
    /// Send the next two frames in swapped order.
    SwapNextTwo,
    /// Stop sending, but keep the port open.
    GoSilent,
    /// Close the port, as a pulled cable does.
    Disconnect,
    /// Restart: sequence numbers start again from 0 with the restart flag set.
    Restart,
}

/// Status bit 0: drives enabled.
const STATUS_DRIVES_ON: u16 = 1;

pub struct EmulatorHandle<P> {
    faults: rtrb::Producer<BoardFault>,
    running: Arc<AtomicBool>,
    frames_sent: Arc<AtomicU64>,
    /// When the board last committed an injected fault, in nanoseconds after `epoch`
    /// (`u64::MAX`: none yet).
    fault_committed_ns: Arc<AtomicU64>,
    epoch: Instant,
    /// The latest the board's thread has woken for a sample, in nanoseconds.
    worst_wake_ns: Arc<AtomicU64>,
    thread: Option<JoinHandle<P>>,
}

impl<P> EmulatorHandle<P> {
    /// Queues a fault; it takes effect on the board's next sample.
    pub fn inject(&mut self, fault: BoardFault) -> bool {
        self.faults.push(fault).is_ok()
    }

    pub fn frames_sent(&self) -> u64 {
        self.frames_sent.load(Ordering::Acquire)
    }

    /// The latest this emulated board has woken for a sample: how long the machine held its
    /// thread back (a real board's sample clock does not stop; a test can tell a link fault
    /// from a stalled emulator by it).
    pub fn worst_wake_late(&self) -> Duration {
        Duration::from_nanos(self.worst_wake_ns.load(Ordering::Acquire))
    }

    /// When the board committed the last fault it was told to, which is when the PC's
    /// detection time starts (a board thread the scheduler holds back commits it late).
    pub fn fault_committed_at(&self) -> Option<Instant> {
        match self.fault_committed_ns.load(Ordering::Acquire) {
            u64::MAX => None,
            ns => Some(self.epoch + Duration::from_nanos(ns)),
        }
    }

    /// Stops the board and returns its plant.
    pub fn stop(mut self) -> Option<P> {
        self.running.store(false, Ordering::Release);
        self.thread.take().and_then(|t| t.join().ok())
    }
}

impl<P> Drop for EmulatorHandle<P> {
    fn drop(&mut self) {
        self.running.store(false, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Runs the board on `port` at `period` (1 ms by default) until stopped.
pub fn spawn<P: BoardPlant>(
    mut port: Box<dyn serialport::SerialPort>,
    mut plant: P,
    period: Duration,
) -> std::io::Result<EmulatorHandle<P>> {
    let (faults, mut fault_rx) = rtrb::RingBuffer::new(16);
    let running = Arc::new(AtomicBool::new(true));
    let frames_sent = Arc::new(AtomicU64::new(0));
    let fault_committed_ns = Arc::new(AtomicU64::new(u64::MAX));
    let epoch = Instant::now();
    let worst_wake_ns = Arc::new(AtomicU64::new(0));
    let (flag, sent, committed, worst_wake) = (
        Arc::clone(&running),
        Arc::clone(&frames_sent),
        Arc::clone(&fault_committed_ns),
        Arc::clone(&worst_wake_ns),
    );
    let _ = port.set_timeout(Duration::from_millis(0));
    let thread = std::thread::Builder::new()
        .name("board-emulator".into())
        .spawn(move || {
            // A board's sample clock does not wait for the scheduler: real-time priority
            // where allowed, and the engine's sleep-then-spin wait.
            let _ = crate::engine::runtime::become_realtime();
            let mut clock = RealClock::with_spin(Duration::from_micros(200));
            let dt = period.as_secs_f64();
            let mut decoder = Decoder::new();
            let mut rx = [0u8; 512];
            let mut enabled = false;
            // The watchdog counts the board's own sample clock, as firmware counts its
            // ticks: a pause of this whole machine stops both ends and trips nothing, while
            // a PC that falls silent as the board runs on trips it.
            let mut watchdog_s = 0.05;
            let mut last_command_s = plant.time_s();
            let mut sequence: u16 = 0;
            let mut flags = STATUS_RESTARTED;
            let (mut drop_left, mut corrupt_next, mut swap_pending, mut silent) =
                (0u32, false, false, false);
            let mut held: Option<([u8; MAX_FRAME], usize)> = None;
            let mut deadline = clock.now();
            while flag.load(Ordering::Acquire) {
                deadline += period;
                let woke = clock.wait_until(deadline);
                let late =
                    u64::try_from(woke.saturating_sub(deadline).as_nanos()).unwrap_or(u64::MAX);
                worst_wake.fetch_max(late, Ordering::AcqRel);
                // Descheduled (a VM pauses us now and then), the board samples on from now
                // instead of sending a burst of frames the PC would take as one jump.
                if woke > deadline + period {
                    deadline = woke;
                }
                // Commands in.
                if let Ok(n) = port.read(&mut rx) {
                    decoder.feed(&rx[..n], |f| match f.map(|f| f.message) {
                        Ok(Message::Config { watchdog_ms, .. }) => {
                            watchdog_s = f64::from(watchdog_ms) * 1e-3;
                            flags &= !STATUS_RESTARTED;
                            last_command_s = plant.time_s();
                        }
                        Ok(message) => {
                            if let Some(enable) = plant.command(&message) {
                                enabled = enable;
                                last_command_s = plant.time_s();
                            }
                        }
                        Err(_) => {}
                    });
                }
                let commit_now = || {
                    let ns = u64::try_from(epoch.elapsed().as_nanos()).unwrap_or(u64::MAX - 1);
                    committed.store(ns, Ordering::Release);
                };
                while let Ok(fault) = fault_rx.pop() {
                    // A swap is committed when its pair goes out, a sample later.
                    if fault != BoardFault::SwapNextTwo {
                        commit_now();
                    }
                    match fault {
                        BoardFault::DropFrames(n) => drop_left += n,
                        BoardFault::CorruptNext => corrupt_next = true,
                        BoardFault::SwapNextTwo => swap_pending = true,
                        BoardFault::GoSilent => silent = true,
                        BoardFault::Disconnect => return plant,
                        BoardFault::Restart => {
                            sequence = 0;
                            flags |= STATUS_RESTARTED;
                            plant.clear_command();
                            enabled = false;
                        }
                    }
                }
                // The plant, with the board's own watchdog.
                let expired = plant.time_s() - last_command_s > watchdog_s;
                flags = (flags & !(STATUS_WATCHDOG | STATUS_DRIVES_ON))
                    | if expired { STATUS_WATCHDOG } else { 0 }
                    | if enabled && !expired {
                        STATUS_DRIVES_ON
                    } else {
                        0
                    };
                plant.advance(enabled && !expired, dt);
                // Sensors out.
                let message = plant.sensors(flags);
                let mut bytes = [0u8; MAX_FRAME];
                let len = encode(sequence, &message, &mut bytes);
                sequence = sequence.wrapping_add(1);
                if silent {
                    continue;
                }
                if drop_left > 0 {
                    drop_left -= 1;
                    continue;
                }
                if corrupt_next {
                    bytes[len - 1] ^= 0xFF;
                    corrupt_next = false;
                }
                if swap_pending {
                    if let Some((first, first_len)) = held.take() {
                        swap_pending = false;
                        commit_now();
                        let _ = port.write_all(&bytes[..len]);
                        let _ = port.write_all(&first[..first_len]);
                        sent.fetch_add(2, Ordering::AcqRel);
                    } else {
                        held = Some((bytes, len));
                    }
                    continue;
                }
                match port.write_all(&bytes[..len]) {
                    Ok(()) => {
                        sent.fetch_add(1, Ordering::AcqRel);
                    }
                    // Nobody reads the line yet (no PC has opened it) and its buffer is full:
                    // the frame is lost, as a UART's would be.
                    Err(e)
                        if matches!(
                            e.kind(),
                            std::io::ErrorKind::TimedOut | std::io::ErrorKind::WouldBlock
                        ) => {}
                    Err(_) => return plant,
                }
            }
            plant
        })?;
    Ok(EmulatorHandle {
        faults,
        running,
        frames_sent,
        fault_committed_ns,
        epoch,
        worst_wake_ns,
        thread: Some(thread),
    })
}
