//! Scriptable external loads on the simulated limb, all applied at a link's cuff (where that
//! link's load cell sits, so the sensors see them as the hardware would).

use nalgebra::{Vector2, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

use crate::control::trajectory::Limb3Trajectory;
use crate::model::limb3::{Limb3, LinkPoint};

/// A load, as scripted in a scenario.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum DisturbanceSpec {
    /// A mass hanging from a link's cuff (the seed's 100 g / 200 g / 500 g). It is rigidly
    /// attached, so it adds inertia as well as weight: the simulator folds it into the link.
    HangingMass { link: usize, mass_kg: f64 },
    /// A constant force in the base frame, on between `start_s` and `end_s`.
    ConstantForce {
        link: usize,
        force_n: [f64; 2],
        start_s: f64,
        end_s: f64,
    },
    /// Bidirectional hand pushes: half-sine pulses normal to the link, alternating in
    /// direction, of unknown (seeded random) size between 60 % and 100 % of `peak_n`.
    HandPushes {
        link: usize,
        peak_n: f64,
        pulse_s: f64,
        interval_s: f64,
        start_s: f64,
        seed: u64,
    },
    /// A therapist's hand guiding the limb along a target: a spring-damper in Cartesian space
    /// at each listed cuff toward where that cuff would be on the target, capped at
    /// `max_force_n` (a hand does not pull without limit).
    GuidingHand {
        links: [bool; 3],
        stiffness_n_per_m: f64,
        damping_ns_per_m: f64,
        max_force_n: f64,
        /// When the hand takes hold; the target is followed from its own time 0 then.
        #[serde(default)]
        start_s: f64,
    },
}

impl DisturbanceSpec {
    /// The seed's named loads for the CLI: `none`, `100g`, `200g`, `500g`, `push`.
    pub fn named(name: &str, link: usize) -> Option<Vec<Self>> {
        let mass = |mass_kg| Some(vec![Self::HangingMass { link, mass_kg }]);
        match name {
            "none" => Some(Vec::new()),
            "100g" => mass(0.1),
            "200g" => mass(0.2),
            "500g" => mass(0.5),
            "push" => Some(vec![Self::HandPushes {
                link,
                peak_n: 8.0,
                pulse_s: 0.4,
                interval_s: 1.7,
                start_s: 1.0,
                seed: 7,
            }]),
            _ => None,
        }
    }
}

/// How many distinct push amplitudes are drawn; pushes cycle through them.
const PUSH_AMPLITUDES: usize = 64;

/// A disturbance ready to evaluate: random draws and the guiding target are prepared once.
#[derive(Clone, Debug)]
pub enum Disturbance {
    ConstantForce {
        link: usize,
        force: Vector2<f64>,
        start_s: f64,
        end_s: f64,
    },
    HandPushes {
        link: usize,
        pulse_s: f64,
        interval_s: f64,
        start_s: f64,
        amplitudes_n: Box<[f64; PUSH_AMPLITUDES]>,
    },
    GuidingHand {
        links: [bool; 3],
        stiffness: f64,
        damping: f64,
        max_force_n: f64,
        start_s: f64,
        target: Box<Limb3Trajectory>,
        /// Where the hand took hold: the target blends from this pose into the trajectory
        /// over `HAND_BLEND_S`, as a hand takes a resting limb along without a jerk.
        from_q: Option<Vector3<f64>>,
    },
}

/// How long a hand that takes hold mid-run takes to blend into its target.
const HAND_BLEND_S: f64 = 2.0;

impl Disturbance {
    /// Builds the force-type disturbances (hanging masses are folded into the plant instead).
    pub fn prepare(spec: &DisturbanceSpec, target: Option<&Limb3Trajectory>) -> Option<Self> {
        match spec {
            DisturbanceSpec::HangingMass { .. } => None,
            DisturbanceSpec::ConstantForce {
                link,
                force_n,
                start_s,
                end_s,
            } => Some(Self::ConstantForce {
                link: *link,
                force: Vector2::from(*force_n),
                start_s: *start_s,
                end_s: *end_s,
            }),
            DisturbanceSpec::HandPushes {
                link,
                peak_n,
                pulse_s,
                interval_s,
                start_s,
                seed,
            } => {
                let mut rng = ChaCha8Rng::seed_from_u64(*seed);
                let amplitudes_n =
                    Box::new(std::array::from_fn(|_| peak_n * rng.gen_range(0.6..=1.0)));
                Some(Self::HandPushes {
                    link: *link,
                    pulse_s: *pulse_s,
                    interval_s: *interval_s,
                    start_s: *start_s,
                    amplitudes_n,
                })
            }
            DisturbanceSpec::GuidingHand {
                links,
                stiffness_n_per_m,
                damping_ns_per_m,
                max_force_n,
                start_s,
            } => target.map(|t| Self::GuidingHand {
                links: *links,
                stiffness: *stiffness_n_per_m,
                damping: *damping_ns_per_m,
                max_force_n: *max_force_n,
                start_s: *start_s,
                target: Box::new(t.clone()),
                from_q: None,
            }),
        }
    }

    /// A guiding hand takes hold at `now_s`, or lets go; other loads are unaffected.
    pub fn engage_hand(&mut self, engaged: bool, now_s: f64, q: &Vector3<f64>) {
        if let Self::GuidingHand {
            start_s, from_q, ..
        } = self
        {
            *start_s = if engaged { now_s } else { f64::INFINITY };
            *from_q = engaged.then_some(*q);
        }
    }

    /// Adds this disturbance's force at each cuff (base frame) at time `t` and state `q, q'`.
    pub fn add_forces(
        &self,
        plant: &Limb3,
        cuffs: &[LinkPoint; 3],
        t: f64,
        q: &Vector3<f64>,
        qd: &Vector3<f64>,
        forces: &mut [Vector2<f64>; 3],
    ) {
        match self {
            Self::ConstantForce {
                link,
                force,
                start_s,
                end_s,
            } => {
                if t >= *start_s && t < *end_s {
                    forces[*link] += force;
                }
            }
            Self::HandPushes {
                link,
                pulse_s,
                interval_s,
                start_s,
                amplitudes_n,
            } => {
                if t < *start_s {
                    return;
                }
                let since = t - start_s;
                let index = (since / interval_s).floor();
                let phase = since - index * interval_s;
                if phase < *pulse_s {
                    let k = index as usize;
                    let direction = if k % 2 == 0 { 1.0 } else { -1.0 };
                    let size = amplitudes_n[k % PUSH_AMPLITUDES] * (PI * phase / pulse_s).sin();
                    let angle = Limb3::link_angles(q)[*link];
                    let normal = Vector2::new(-angle.sin(), angle.cos());
                    forces[*link] += direction * size * normal;
                }
            }
            Self::GuidingHand {
                links,
                stiffness,
                damping,
                max_force_n,
                start_s,
                target,
                from_q,
            } => {
                if t < *start_s {
                    return;
                }
                let sp = target.setpoint(t - start_s);
                let mut q_target = Vector3::from(sp.q);
                let mut qd_target = Vector3::from(sp.qd);
                let since = t - start_s;
                if let (Some(from), true) = (from_q, since < HAND_BLEND_S) {
                    // Smoothstep from the pose taken hold of into the trajectory.
                    let x = since / HAND_BLEND_S;
                    let w = x * x * (3.0 - 2.0 * x);
                    let dw = 6.0 * x * (1.0 - x) / HAND_BLEND_S;
                    let gap = q_target - *from;
                    qd_target = w * qd_target + dw * gap;
                    q_target = from + w * gap;
                }
                for (i, cuff) in cuffs.iter().enumerate() {
                    if !links[i] {
                        continue;
                    }
                    let p = plant.point_in_base(q, *cuff);
                    let v = plant.point_jacobian(q, *cuff) * qd;
                    let p_target = plant.point_in_base(&q_target, *cuff);
                    let v_target = plant.point_jacobian(&q_target, *cuff) * qd_target;
                    let mut f = *stiffness * (p_target - p) + *damping * (v_target - v);
                    let norm = f.norm();
                    if norm > *max_force_n {
                        f *= max_force_n / norm;
                    }
                    forces[i] += f;
                }
            }
        }
    }
}
