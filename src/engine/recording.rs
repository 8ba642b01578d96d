//! What the async side makes of the sample stream: the trained trajectory of a Training
//! session and the reference torque of a first, unloaded Run (the seed's Sets 1 and 2).

use super::core::{EngineSample, ModeTag};
use crate::control::trajectory::TrajectoryTable;
use crate::scenario::limb3::ReferenceTorque;

/// The Training samples as a trajectory table: every `keep_every`-th tick (50 Hz from 1 kHz
/// with 20 keeps the motion and drops the encoder's quantisation steps), time from the first
/// Training tick. `None` if there are fewer than two.
pub fn trained_trajectory(samples: &[EngineSample], keep_every: usize) -> Option<TrajectoryTable> {
    let training: Vec<&EngineSample> = samples
        .iter()
        .filter(|s| s.mode == ModeTag::Training)
        .collect();
    let first = training.first()?.t_s;
    let kept: Vec<&&EngineSample> = training.iter().step_by(keep_every.max(1)).collect();
    if kept.len() < 2 {
        return None;
    }
    Some(TrajectoryTable {
        time_s: kept.iter().map(|s| s.t_s - first).collect(),
        angles_rad: kept.iter().map(|s| s.limb.q).collect(),
    })
}

/// The reference torque of the first replay in `samples`: `tau_R` is the interaction torque
/// measured then, the joint torque is drive plus interaction, both indexed by trajectory time.
pub fn reference_torque(samples: &[EngineSample]) -> Option<ReferenceTorque> {
    let mut reference = ReferenceTorque::default();
    for s in samples {
        let Some(t) = s.traj_t_s else { continue };
        if reference.time_s.last().is_some_and(|last| t <= *last) {
            // The next repetition (or a pause): the first replay is complete.
            if t < reference.time_s.last().copied().unwrap_or(0.0) {
                break;
            }
            continue;
        }
        reference.time_s.push(t);
        reference.tau_r_nm.push(s.limb.tau_h);
        reference
            .tau_joint_nm
            .push(std::array::from_fn(|j| s.limb.tau[j] + s.limb.tau_h[j]));
    }
    (reference.time_s.len() >= 2).then_some(reference)
}
