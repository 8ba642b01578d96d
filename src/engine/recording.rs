//! What the async side makes of the sample stream: the trained trajectory of a Training
//! session and the reference torque of a first, unloaded Run (the seed's Sets 1 and 2). Both
//! are built one sample at a time, so a recorder need not keep a session's samples.

use super::core::{EngineSample, ModeTag};
use crate::control::trajectory::TrajectoryTable;
use crate::scenario::limb3::ReferenceTorque;

/// Every `keep_every`-th Training tick (50 Hz from 1 kHz with 20 keeps the motion and drops
/// the encoder's quantisation steps), time from the first Training tick.
#[derive(Clone, Debug)]
pub struct TrainedTrajectoryBuilder {
    keep_every: usize,
    seen: usize,
    first_t_s: f64,
    table: TrajectoryTable,
}

impl TrainedTrajectoryBuilder {
    pub fn new(keep_every: usize) -> Self {
        Self {
            keep_every: keep_every.max(1),
            seen: 0,
            first_t_s: 0.0,
            table: TrajectoryTable {
                time_s: Vec::new(),
                angles_rad: Vec::new(),
            },
        }
    }

    pub fn push(&mut self, s: &EngineSample) {
        if s.mode != ModeTag::Training {
            return;
        }
        if self.seen == 0 {
            self.first_t_s = s.t_s;
        }
        if self.seen % self.keep_every == 0 {
            self.table.time_s.push(s.t_s - self.first_t_s);
            self.table.angles_rad.push(s.limb.q);
        }
        self.seen += 1;
    }

    /// The table, or `None` if it has fewer than two points.
    pub fn finish(self) -> Option<TrajectoryTable> {
        (self.table.time_s.len() >= 2).then_some(self.table)
    }
}

/// The first replay's torques: `tau_R` is the interaction torque measured then, the joint
/// torque is drive plus interaction, both indexed by trajectory time.
#[derive(Clone, Debug, Default)]
pub struct ReferenceBuilder {
    reference: ReferenceTorque,
    complete: bool,
}

impl ReferenceBuilder {
    pub fn push(&mut self, s: &EngineSample) {
        let Some(t) = s.traj_t_s else { return };
        if self.complete {
            return;
        }
        if let Some(last) = self.reference.time_s.last().copied() {
            if t < last {
                // The next repetition: the first replay is complete.
                self.complete = true;
                return;
            }
            if t <= last {
                // A paused clock.
                return;
            }
        }
        self.reference.time_s.push(t);
        self.reference.tau_r_nm.push(s.limb.tau_h);
        self.reference
            .tau_joint_nm
            .push(std::array::from_fn(|j| s.limb.tau[j] + s.limb.tau_h[j]));
    }

    pub fn finish(self) -> Option<ReferenceTorque> {
        (self.reference.time_s.len() >= 2).then_some(self.reference)
    }
}

/// The Training samples as a trajectory table. `None` if there are fewer than two.
pub fn trained_trajectory(samples: &[EngineSample], keep_every: usize) -> Option<TrajectoryTable> {
    let mut b = TrainedTrajectoryBuilder::new(keep_every);
    samples.iter().for_each(|s| b.push(s));
    b.finish()
}

/// The reference torque of the first replay in `samples`.
pub fn reference_torque(samples: &[EngineSample]) -> Option<ReferenceTorque> {
    let mut b = ReferenceBuilder::default();
    samples.iter().for_each(|s| b.push(s));
    b.finish()
}
