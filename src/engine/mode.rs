//! The engine's modes and the only transitions between them. `transition` is pure: it either
//! names the next mode or refuses with a reason the console can show.

use serde::Serialize;

use super::supervisor::StopCause;

/// Which joints a Training or Run acts on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub struct JointMask(pub [bool; 3]);

impl JointMask {
    pub const ALL: Self = Self([true; 3]);

    pub fn one(joint: usize) -> Self {
        let mut m = [false; 3];
        if let Some(j) = m.get_mut(joint) {
            *j = true;
        }
        Self(m)
    }

    pub fn is_empty(&self) -> bool {
        !self.0.iter().any(|j| *j)
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, serde::Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum DeviceKind {
    Limb3,
    Bws,
}

impl DeviceKind {
    pub fn as_str(&self) -> &'static str {
        match self {
            Self::Limb3 => "limb3",
            Self::Bws => "bws",
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
#[serde(rename_all = "snake_case", tag = "mode")]
pub enum Mode {
    /// Drives off (limb) or holding the support force (BWS).
    Idle,
    /// Manual jogging and setting of joint zeros.
    Calibrate,
    /// Back-drivable limb following the therapist's hand; the motion is recorded.
    Training { joints: JointMask },
    /// Replaying a trained trajectory.
    Run { joints: JointMask },
    /// Body-weight support following its pattern.
    Bws,
    /// A Run or BWS session held in place: by the therapist, or because the controlling
    /// client's heartbeat stopped.
    Paused {
        resume_to: Resumable,
        by_watchdog: bool,
    },
    /// Latched: the device is in its safe state until an explicit reset.
    ProtectiveStop { cause: StopCause, tick: u64 },
}

/// The modes a pause can return to.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Resumable {
    Training { joints: JointMask },
    Run { joints: JointMask },
    Bws,
}

/// What a client asks the engine to do.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Request {
    Calibrate,
    StartTraining {
        joints: JointMask,
    },
    StartRun {
        joints: JointMask,
    },
    StartBws,
    Pause,
    Resume,
    /// Ends the current activity normally, back to Idle.
    Stop,
    EStop,
    ResetStop,
}

/// Why a request was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, thiserror::Error)]
#[serde(rename_all = "snake_case")]
pub enum Refusal {
    #[error("the device is in a protective stop: reset it first")]
    StopLatched,
    #[error("this needs the device idle")]
    NotIdle,
    #[error("this device cannot do that (limb modes on a BWS unit or the reverse)")]
    WrongDevice,
    #[error("nothing is running to pause")]
    NothingToPause,
    #[error("nothing is paused")]
    NotPaused,
    #[error("there is no protective stop to reset")]
    NoStop,
    #[error("choose at least one joint")]
    NoJoints,
}

/// The next mode for `request`, or why not. E-stop is accepted in every mode.
pub fn transition(
    mode: &Mode,
    request: &Request,
    device: DeviceKind,
    tick: u64,
) -> Result<Mode, Refusal> {
    use Mode::*;
    if let Request::EStop = request {
        return Ok(ProtectiveStop {
            cause: StopCause::EStop,
            tick,
        });
    }
    if let ProtectiveStop { .. } = mode {
        return match request {
            Request::ResetStop => Ok(Idle),
            _ => Err(Refusal::StopLatched),
        };
    }
    let limb_only = |next: Mode| {
        if device == DeviceKind::Limb3 {
            Ok(next)
        } else {
            Err(Refusal::WrongDevice)
        }
    };
    match (mode, request) {
        (_, Request::ResetStop) => Err(Refusal::NoStop),
        (_, Request::Stop) => Ok(Idle),
        (Idle, Request::Calibrate) => limb_only(Calibrate),
        (Idle, Request::StartTraining { joints })
        | (Calibrate, Request::StartTraining { joints }) => {
            if joints.is_empty() {
                return Err(Refusal::NoJoints);
            }
            limb_only(Training { joints: *joints })
        }
        (Idle, Request::StartRun { joints }) => {
            if joints.is_empty() {
                return Err(Refusal::NoJoints);
            }
            limb_only(Run { joints: *joints })
        }
        (Idle, Request::StartBws) => {
            if device == DeviceKind::Bws {
                Ok(Bws)
            } else {
                Err(Refusal::WrongDevice)
            }
        }
        (Training { joints }, Request::Pause) => Ok(Paused {
            resume_to: Resumable::Training { joints: *joints },
            by_watchdog: false,
        }),
        (Run { joints }, Request::Pause) => Ok(Paused {
            resume_to: Resumable::Run { joints: *joints },
            by_watchdog: false,
        }),
        (Bws, Request::Pause) => Ok(Paused {
            resume_to: Resumable::Bws,
            by_watchdog: false,
        }),
        (Paused { .. }, Request::Pause) => Ok(*mode),
        (_, Request::Pause) => Err(Refusal::NothingToPause),
        (Paused { resume_to, .. }, Request::Resume) => Ok(match resume_to {
            Resumable::Training { joints } => Training { joints: *joints },
            Resumable::Run { joints } => Run { joints: *joints },
            Resumable::Bws => Bws,
        }),
        (_, Request::Resume) => Err(Refusal::NotPaused),
        (
            _,
            Request::Calibrate
            | Request::StartTraining { .. }
            | Request::StartRun { .. }
            | Request::StartBws,
        ) => Err(Refusal::NotIdle),
        (_, Request::EStop) => Ok(ProtectiveStop {
            cause: StopCause::EStop,
            tick,
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const LIMB: DeviceKind = DeviceKind::Limb3;

    #[test]
    fn the_seed_workflow_is_allowed() {
        let mut m = Mode::Idle;
        for r in [
            Request::Calibrate,
            Request::StartTraining {
                joints: JointMask::one(0),
            },
            Request::Stop,
            Request::StartRun {
                joints: JointMask::ALL,
            },
            Request::Pause,
            Request::Resume,
            Request::Stop,
        ] {
            m = transition(&m, &r, LIMB, 0).unwrap();
        }
        assert_eq!(m, Mode::Idle);
    }

    #[test]
    fn e_stop_latches_from_every_mode_and_only_reset_clears_it() {
        let run = Mode::Run {
            joints: JointMask::ALL,
        };
        let modes = [
            Mode::Idle,
            Mode::Calibrate,
            Mode::Training {
                joints: JointMask::ALL,
            },
            run,
            Mode::Bws,
            Mode::Paused {
                resume_to: Resumable::Bws,
                by_watchdog: true,
            },
        ];
        for m in modes {
            let stopped = transition(&m, &Request::EStop, LIMB, 42).unwrap();
            assert_eq!(
                stopped,
                Mode::ProtectiveStop {
                    cause: StopCause::EStop,
                    tick: 42
                }
            );
            for r in [
                Request::Calibrate,
                Request::StartRun {
                    joints: JointMask::ALL,
                },
                Request::Resume,
                Request::Stop,
                Request::Pause,
            ] {
                assert_eq!(
                    transition(&stopped, &r, LIMB, 43),
                    Err(Refusal::StopLatched),
                    "{r:?}"
                );
            }
            assert_eq!(
                transition(&stopped, &Request::ResetStop, LIMB, 44),
                Ok(Mode::Idle)
            );
        }
    }

    #[test]
    fn illegal_transitions_are_refused_with_a_reason() {
        let run = Mode::Run {
            joints: JointMask::ALL,
        };
        assert_eq!(
            transition(&run, &Request::Calibrate, LIMB, 0),
            Err(Refusal::NotIdle)
        );
        assert_eq!(
            transition(
                &run,
                &Request::StartTraining {
                    joints: JointMask::ALL
                },
                LIMB,
                0
            ),
            Err(Refusal::NotIdle)
        );
        assert_eq!(
            transition(&Mode::Idle, &Request::Pause, LIMB, 0),
            Err(Refusal::NothingToPause)
        );
        assert_eq!(
            transition(&Mode::Idle, &Request::Resume, LIMB, 0),
            Err(Refusal::NotPaused)
        );
        assert_eq!(
            transition(&Mode::Idle, &Request::ResetStop, LIMB, 0),
            Err(Refusal::NoStop)
        );
        assert_eq!(
            transition(&Mode::Idle, &Request::StartBws, LIMB, 0),
            Err(Refusal::WrongDevice)
        );
        assert_eq!(
            transition(&Mode::Idle, &Request::Calibrate, DeviceKind::Bws, 0),
            Err(Refusal::WrongDevice)
        );
        assert_eq!(
            transition(
                &Mode::Idle,
                &Request::StartRun {
                    joints: JointMask([false; 3])
                },
                LIMB,
                0
            ),
            Err(Refusal::NoJoints)
        );
        assert_eq!(
            transition(&Mode::Idle, &Request::StartBws, DeviceKind::Bws, 0),
            Ok(Mode::Bws)
        );
    }
}
