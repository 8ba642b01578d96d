//! The engine as the async side keeps it: the real-time thread, and a pump thread that
//! drains the engine's queues a few hundred times a second and hands samples and events
//! on: in order to the recorder (blocking only the pump, never the engine: a stalled
//! recorder fills the engine's 8-second sample queue, whose overflow the samples count),
//! and to live subscribers through broadcast channels, where a slow reader loses messages
//! rather than slowing anyone.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, SystemTime};

use tokio::sync::{broadcast, mpsc, watch};

use super::clock::RealClock;
use super::core::{EngineCommand, EngineConfig, EngineCore, EngineEvent, EngineSample};
use super::mode::{transition, DeviceKind, Mode, Refusal, Request};
use super::runtime::{self, EngineError, EngineStatus};
use crate::device::{BwsDrive, Device};
use crate::store::recorder::RecorderInput;

/// How often the pump drains the engine's queues.
pub const PUMP_PERIOD: Duration = Duration::from_millis(2);
/// How long a request waits for the engine to act on it.
const REQUEST_TIMEOUT: Duration = Duration::from_secs(2);

#[derive(Debug, thiserror::Error)]
pub enum HostError {
    #[error(transparent)]
    Engine(#[from] EngineError),
    #[error("the engine's command queue is full; try again")]
    Busy,
    #[error("the engine did not answer within {0:?}")]
    NoAnswer(Duration),
    #[error("{0}")]
    Refused(Refusal),
    #[error("no trajectory is loaded for the Run")]
    NoTrajectory,
}

/// Samples as live subscribers get them: with the wall-clock time the pump took them from
/// the engine (the newest is at most one pump period older than that).
#[derive(Clone, Debug)]
pub struct LiveBatch {
    pub samples: Arc<[EngineSample]>,
    pub drained_at: SystemTime,
}

pub struct EngineHost {
    commands: Mutex<rtrb::Producer<EngineCommand>>,
    mode: watch::Receiver<Mode>,
    status: watch::Receiver<EngineStatus>,
    events: broadcast::Sender<EngineEvent>,
    samples: broadcast::Sender<LiveBatch>,
    device: DeviceKind,
    bws_drive: BwsDrive,
    /// The limits the engine started with (a patient's narrow them per session).
    limits: super::supervisor::SafetyLimits,
    tick_hz: f64,
    running: Arc<AtomicBool>,
    pump: Option<JoinHandle<()>>,
}

impl EngineHost {
    /// Starts the engine on `device` at `config.tick_hz` in real time, feeding `recorder`.
    pub fn start(
        device: Box<dyn Device>,
        config: EngineConfig,
        recorder: mpsc::Sender<RecorderInput>,
    ) -> Result<Self, HostError> {
        let kind = device.kind();
        let bws_drive = device.bws_drive();
        let (core, queues) = EngineCore::new(device, config);
        let mut handle = runtime::spawn(core, queues, RealClock::default(), config.tick_hz)?;
        // The command end stays here; the pump takes the rest of the handle.
        let (placeholder, _) = rtrb::RingBuffer::new(1);
        let commands = std::mem::replace(&mut handle.queues.commands, placeholder);
        let (mode_tx, mode) = watch::channel(Mode::Idle);
        let (status_tx, status) = watch::channel(EngineStatus::default());
        let (events, _) = broadcast::channel(256);
        let (samples, _) = broadcast::channel(512);
        let running = Arc::new(AtomicBool::new(true));
        let pump = {
            let running = Arc::clone(&running);
            let events = events.clone();
            let samples = samples.clone();
            std::thread::Builder::new()
                .name("rehab-pump".into())
                .spawn(move || {
                    while running.load(Ordering::Acquire) {
                        pump_once(
                            &mut handle,
                            &mode_tx,
                            &status_tx,
                            &events,
                            &samples,
                            &recorder,
                        );
                        std::thread::sleep(PUMP_PERIOD);
                    }
                    pump_once(
                        &mut handle,
                        &mode_tx,
                        &status_tx,
                        &events,
                        &samples,
                        &recorder,
                    );
                    if let Err(e) = handle.shutdown() {
                        tracing::error!("engine shutdown: {e}");
                    }
                })
                .map_err(EngineError::from)?
        };
        Ok(Self {
            commands: Mutex::new(commands),
            mode,
            status,
            events,
            samples,
            device: kind,
            bws_drive,
            limits: config.limits,
            tick_hz: config.tick_hz,
            running,
            pump: Some(pump),
        })
    }

    pub fn device(&self) -> DeviceKind {
        self.device
    }

    /// The limits the engine started with, before any patient's.
    pub fn limits(&self) -> super::supervisor::SafetyLimits {
        self.limits
    }

    /// How the BWS unit's motor takes its command (torque for the limb).
    pub fn bws_drive(&self) -> BwsDrive {
        self.bws_drive
    }

    pub fn tick_hz(&self) -> f64 {
        self.tick_hz
    }

    pub fn mode(&self) -> Mode {
        *self.mode.borrow()
    }

    pub fn status(&self) -> EngineStatus {
        *self.status.borrow()
    }

    pub fn subscribe_events(&self) -> broadcast::Receiver<EngineEvent> {
        self.events.subscribe()
    }

    pub fn subscribe_samples(&self) -> broadcast::Receiver<LiveBatch> {
        self.samples.subscribe()
    }

    /// Queues a command for the next tick.
    pub fn send(&self, command: EngineCommand) -> Result<(), HostError> {
        let mut commands = self.commands.lock().map_err(|_| HostError::Busy)?;
        commands.push(command).map_err(|_| HostError::Busy)
    }

    /// Asks for a mode change and waits until the engine has made it (or refused). Checked
    /// here first against the mode last seen, so an obvious refusal costs no round trip;
    /// the engine stays the authority.
    pub async fn request(&self, request: Request) -> Result<Mode, HostError> {
        let current = self.mode();
        if request != Request::EStop {
            match transition(&current, &request, self.device, 0) {
                Err(reason) => return Err(HostError::Refused(reason)),
                Ok(next) if same_mode(&next, &current) => return Ok(current),
                Ok(_) => {}
            }
        } else if matches!(current, Mode::ProtectiveStop { .. }) {
            return Ok(current);
        }
        let mut events = self.events.subscribe();
        self.send(EngineCommand::Request(request))?;
        let answer = async {
            loop {
                match events.recv().await {
                    Ok(EngineEvent::ModeChanged { to, .. }) => return Ok(to),
                    Ok(EngineEvent::Refused { reason, .. }) => {
                        return Err(HostError::Refused(reason))
                    }
                    Ok(EngineEvent::NoTrajectory { .. }) => return Err(HostError::NoTrajectory),
                    Ok(_) | Err(broadcast::error::RecvError::Lagged(_)) => {}
                    Err(broadcast::error::RecvError::Closed) => {
                        return Err(HostError::NoAnswer(REQUEST_TIMEOUT))
                    }
                }
            }
        };
        tokio::time::timeout(REQUEST_TIMEOUT, answer)
            .await
            .map_err(|_| HostError::NoAnswer(REQUEST_TIMEOUT))?
    }

    /// Stops the pump and the engine (also done on drop).
    pub fn shutdown(mut self) {
        self.stop();
    }

    fn stop(&mut self) {
        self.running.store(false, Ordering::Release);
        if let Some(pump) = self.pump.take() {
            let _ = pump.join();
        }
    }
}

impl Drop for EngineHost {
    fn drop(&mut self) {
        self.stop();
    }
}

/// Modes equal apart from the tick a stop happened at.
fn same_mode(a: &Mode, b: &Mode) -> bool {
    match (a, b) {
        (Mode::ProtectiveStop { .. }, Mode::ProtectiveStop { .. }) => true,
        _ => a == b,
    }
}

fn pump_once(
    handle: &mut runtime::EngineHandle,
    mode: &watch::Sender<Mode>,
    status: &watch::Sender<EngineStatus>,
    events: &broadcast::Sender<EngineEvent>,
    samples: &broadcast::Sender<LiveBatch>,
    recorder: &mpsc::Sender<RecorderInput>,
) {
    // Samples first, then events: an event is queued before the sample of its tick, so
    // every event of the drained ticks is in hand and goes out ahead of their samples.
    let mut batch = Vec::new();
    while let Ok(s) = handle.queues.samples.pop() {
        batch.push(s);
    }
    while let Ok(event) = handle.queues.events.pop() {
        if let EngineEvent::ModeChanged { to, .. } = event {
            mode.send_replace(to);
        }
        let _ = events.send(event);
        let _ = recorder.blocking_send(RecorderInput::Event(event));
    }
    while handle.queues.garbage.pop().is_ok() {}
    if !batch.is_empty() {
        let batch: Arc<[EngineSample]> = batch.into();
        let _ = samples.send(LiveBatch {
            samples: Arc::clone(&batch),
            drained_at: SystemTime::now(),
        });
        let _ = recorder.blocking_send(RecorderInput::Samples(batch));
    }
    status.send_replace(handle.status());
}
