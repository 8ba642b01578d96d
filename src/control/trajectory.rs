//! Set-point trajectories: joint space for the limb robot, passive-part position for the BWS
//! unit. Construction may allocate (recorded tables); sampling never does.

use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

use super::gait::{harmonics, normal_gait_series, FourierSeries};
use super::spline::{CubicSpline, SplineError};

/// Set angle, speed and acceleration of the three joints at one instant.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct JointSetpoint {
    pub q: [f64; 3],
    pub qd: [f64; 3],
    pub qdd: [f64; 3],
}

/// A recorded table (time, angle per joint), e.g. from a Training session or a file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrajectoryTable {
    pub time_s: Vec<f64>,
    /// Hip, knee, ankle angles in radians, one row per time.
    pub angles_rad: Vec<[f64; 3]>,
}

/// Joint-space trajectories for the limb robot.
#[derive(Clone, Debug, PartialEq)]
pub enum Limb3Trajectory {
    /// `q_j = offset_j + amplitude_j sin(2 pi f t + phase_j)`.
    Sinusoid {
        offset_rad: [f64; 3],
        amplitude_rad: [f64; 3],
        frequency_hz: f64,
        phase_rad: [f64; 3],
        duration_s: f64,
    },
    /// Normal gait (see [`super::gait`]) mapped onto the robot's joints:
    /// `q = offset + sign * scale * anatomical`. Knee flexion bends the shank backwards, so the
    /// knee's sign is negative with the DH convention of the seed.
    Gait {
        series: [FourierSeries; 3],
        offset_rad: [f64; 3],
        sign: [f64; 3],
        scale: f64,
        duration_s: f64,
    },
    /// Recorded samples through a natural cubic spline per joint (C2: smooth velocity and
    /// acceleration); held at the last sample after the end.
    Table { splines: [CubicSpline; 3] },
}

impl Limb3Trajectory {
    /// Named trajectories of the CLI.
    pub const NAMES: [&'static str; 3] = ["gait", "hip-sine", "sine"];

    pub fn named(name: &str, duration_s: f64) -> Option<Self> {
        match name {
            // Rehabilitation cadence: one gait cycle in 4 s, range of motion at 60 %.
            "gait" => Some(Self::gait(4.0, 0.6, duration_s)),
            "hip-sine" => Some(Self::Sinusoid {
                offset_rad: [0.0; 3],
                amplitude_rad: [0.4, 0.0, 0.0],
                frequency_hz: 0.25,
                phase_rad: [0.0; 3],
                duration_s,
            }),
            "sine" => Some(Self::Sinusoid {
                offset_rad: [0.0, -0.3, 0.0],
                amplitude_rad: [0.35, 0.3, 0.2],
                frequency_hz: 0.25,
                phase_rad: [0.0, PI / 2.0, PI],
                duration_s,
            }),
            _ => None,
        }
    }

    pub fn gait(period_s: f64, scale: f64, duration_s: f64) -> Self {
        Self::Gait {
            series: normal_gait_series(period_s),
            offset_rad: [0.0; 3],
            sign: [1.0, -1.0, 1.0],
            scale,
            duration_s,
        }
    }

    pub fn from_table(table: &TrajectoryTable) -> Result<Self, SplineError> {
        let column = |j: usize| -> Vec<f64> { table.angles_rad.iter().map(|row| row[j]).collect() };
        Ok(Self::Table {
            splines: [
                CubicSpline::natural(&table.time_s, &column(0))?,
                CubicSpline::natural(&table.time_s, &column(1))?,
                CubicSpline::natural(&table.time_s, &column(2))?,
            ],
        })
    }

    /// Natural length of the trajectory in seconds.
    pub fn duration_s(&self) -> f64 {
        match self {
            Self::Sinusoid { duration_s, .. } | Self::Gait { duration_s, .. } => *duration_s,
            Self::Table { splines } => splines[0].end() - splines[0].start(),
        }
    }

    pub fn setpoint(&self, t: f64) -> JointSetpoint {
        let mut sp = JointSetpoint::default();
        match self {
            Self::Sinusoid {
                offset_rad,
                amplitude_rad,
                frequency_hz,
                phase_rad,
                ..
            } => {
                let w = 2.0 * PI * frequency_hz;
                for j in 0..3 {
                    let (s, c) = (w * t + phase_rad[j]).sin_cos();
                    sp.q[j] = offset_rad[j] + amplitude_rad[j] * s;
                    sp.qd[j] = amplitude_rad[j] * w * c;
                    sp.qdd[j] = -amplitude_rad[j] * w * w * s;
                }
            }
            Self::Gait {
                series,
                offset_rad,
                sign,
                scale,
                ..
            } => {
                // All three curves share the gait period.
                let h = harmonics(t, series[0].period_s);
                for j in 0..3 {
                    let [q, qd, qdd] = series[j].evaluate_harmonics(&h);
                    let k = sign[j] * scale;
                    sp.q[j] = offset_rad[j] + k * q;
                    sp.qd[j] = k * qd;
                    sp.qdd[j] = k * qdd;
                }
            }
            Self::Table { splines } => {
                for j in 0..3 {
                    let d = splines[j].evaluate(splines[j].start() + t);
                    sp.q[j] = d.value;
                    sp.qd[j] = d.first;
                    sp.qdd[j] = d.second;
                }
            }
        }
        sp
    }
}

/// Set position of the BWS passive part and its first three derivatives (eq. 10's
/// derivative needs `x_d'''`).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PassiveSetpoint {
    pub x_m: f64,
    pub v_m_per_s: f64,
    pub a_m_per_s2: f64,
    pub jerk_m_per_s3: f64,
}

/// Passive-part patterns of the BWS seed.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum PassivePattern {
    /// Eq. (20): `x_d = 0.008 (sin 2 pi t - sin 4 pi t)`, a patient's gait (variants 1, 2).
    PatientGait,
    /// Eq. (21): `x_d = 0.006 sin 4 pi t`, healthy gait (variant 3 and the experiment).
    HealthyGait,
    /// `x_d = amplitude sin(2 pi f t)`.
    Sinusoid { amplitude_m: f64, frequency_hz: f64 },
    /// Hold the chair still: constant-force support.
    Hold,
    /// A recorded pattern, looped; its samples travel separately (see
    /// [`RecordedPattern`]), so this variant stays `Copy`. Evaluated alone it holds still.
    Recorded,
}

impl PassivePattern {
    /// Angular frequency of the pattern's fundamental, rad/s (0 when it holds still).
    pub fn fundamental_rad_per_s(&self) -> f64 {
        match *self {
            Self::PatientGait => 2.0 * PI,
            Self::HealthyGait => 4.0 * PI,
            Self::Sinusoid { frequency_hz, .. } => 2.0 * PI * frequency_hz,
            Self::Hold | Self::Recorded => 0.0,
        }
    }

    pub fn setpoint(&self, t: f64) -> PassiveSetpoint {
        self.setpoint_from_phase((self.fundamental_rad_per_s() * t).sin_cos())
    }

    /// The set-point from `(sin, cos)` of the fundamental's phase: every pattern is a sum of
    /// `a sin(k w t)` terms, so one phase gives all of them.
    fn setpoint_from_phase(&self, base: (f64, f64)) -> PassiveSetpoint {
        let mut out = PassiveSetpoint::default();
        let mut add = |a: f64, w: f64, (s, c): (f64, f64)| {
            out.x_m += a * s;
            out.v_m_per_s += a * w * c;
            out.a_m_per_s2 -= a * w * w * s;
            out.jerk_m_per_s3 -= a * w * w * w * c;
        };
        let w = self.fundamental_rad_per_s();
        match *self {
            Self::PatientGait => {
                add(0.008, w, base);
                add(
                    -0.008,
                    2.0 * w,
                    (2.0 * base.0 * base.1, base.1 * base.1 - base.0 * base.0),
                );
            }
            Self::HealthyGait => add(0.006, w, base),
            Self::Sinusoid { amplitude_m, .. } => add(amplitude_m, w, base),
            Self::Hold | Self::Recorded => {}
        }
        out
    }

    /// Samples at `t0 + k dt` for k = 0, 1, ... without a `sin_cos` per sample (the phase is
    /// rotated by a fixed step and re-anchored exactly every [`RESYNC_SAMPLES`]), for the
    /// 20 kHz BWS law.
    pub fn sampler(&self, t0: f64, dt: f64) -> PassiveSampler {
        let w = self.fundamental_rad_per_s();
        PassiveSampler {
            pattern: *self,
            t0,
            dt,
            index: 0,
            phase: (w * t0).sin_cos(),
            step: (w * dt).sin_cos(),
        }
    }
}

/// Samples between exact re-anchorings of a [`PassiveSampler`]'s phase; the rotation's
/// rounding grows by about 1e-16 per step, so the drift stays below 1e-12.
pub const RESYNC_SAMPLES: u64 = 4096;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PassiveSampler {
    pattern: PassivePattern,
    t0: f64,
    dt: f64,
    index: u64,
    phase: (f64, f64),
    step: (f64, f64),
}

impl PassiveSampler {
    /// Time of the next sample.
    pub fn time_s(&self) -> f64 {
        self.t0 + self.index as f64 * self.dt
    }

    /// The set-point at [`Self::time_s`], then advances one step.
    pub fn next_setpoint(&mut self) -> PassiveSetpoint {
        let out = self.pattern.setpoint_from_phase(self.phase);
        self.index += 1;
        if self.index % RESYNC_SAMPLES == 0 {
            self.phase = (self.pattern.fundamental_rad_per_s() * self.time_s()).sin_cos();
        } else {
            let (s, c) = self.phase;
            let (sd, cd) = self.step;
            self.phase = (s * cd + c * sd, c * cd - s * sd);
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn finite_difference_check(f: impl Fn(f64) -> [f64; 4], t: f64) {
        let h = 1e-6;
        let lo = f(t - h);
        let hi = f(t + h);
        let mid = f(t);
        for k in 0..3 {
            let fd = (hi[k] - lo[k]) / (2.0 * h);
            assert!(
                (fd - mid[k + 1]).abs() < 1e-4 * (1.0 + mid[k + 1].abs()),
                "derivative {k}: {fd} vs {}",
                mid[k + 1]
            );
        }
    }

    #[test]
    fn passive_patterns_are_eq_20_and_21_with_consistent_derivatives() {
        let as_array = |p: PassivePattern| {
            move |t: f64| {
                let s = p.setpoint(t);
                [s.x_m, s.v_m_per_s, s.a_m_per_s2, s.jerk_m_per_s3]
            }
        };
        for k in 0..20 {
            let t = 0.0731 * f64::from(k);
            let eq20 = 0.008 * ((2.0 * PI * t).sin() - (4.0 * PI * t).sin());
            let eq21 = 0.006 * (4.0 * PI * t).sin();
            assert!((PassivePattern::PatientGait.setpoint(t).x_m - eq20).abs() < 1e-15);
            assert!((PassivePattern::HealthyGait.setpoint(t).x_m - eq21).abs() < 1e-15);
            finite_difference_check(as_array(PassivePattern::PatientGait), t);
            finite_difference_check(as_array(PassivePattern::HealthyGait), t);
        }
    }

    #[test]
    fn sampler_matches_direct_evaluation() {
        for pattern in [
            PassivePattern::PatientGait,
            PassivePattern::HealthyGait,
            PassivePattern::Sinusoid {
                amplitude_m: 0.01,
                frequency_hz: 0.7,
            },
        ] {
            let mut sampler = pattern.sampler(0.3, 5e-5);
            for k in 0..50_000u32 {
                let t = 0.3 + f64::from(k) * 5e-5;
                let (a, b) = (sampler.next_setpoint(), pattern.setpoint(t));
                assert!((a.x_m - b.x_m).abs() < 1e-14, "{pattern:?} at {t}");
                assert!(
                    (a.jerk_m_per_s3 - b.jerk_m_per_s3).abs()
                        < 1e-9 * (1.0 + b.jerk_m_per_s3.abs())
                );
            }
        }
    }

    #[test]
    fn joint_trajectories_have_consistent_derivatives() {
        let table = TrajectoryTable {
            time_s: (0..50).map(|k| 0.1 * f64::from(k)).collect(),
            angles_rad: (0..50)
                .map(|k| {
                    let t = 0.1 * f64::from(k);
                    [t.sin(), 0.5 * t.cos(), 0.1 * t]
                })
                .collect(),
        };
        let trajectories = [
            Limb3Trajectory::named("gait", 8.0).unwrap(),
            Limb3Trajectory::named("sine", 8.0).unwrap(),
            Limb3Trajectory::from_table(&table).unwrap(),
        ];
        for traj in &trajectories {
            for k in 1..40 {
                let t = 0.1 * f64::from(k) + 0.013;
                let h = 1e-6;
                let (lo, mid, hi) = (traj.setpoint(t - h), traj.setpoint(t), traj.setpoint(t + h));
                for j in 0..3 {
                    let v = (hi.q[j] - lo.q[j]) / (2.0 * h);
                    let a = (hi.qd[j] - lo.qd[j]) / (2.0 * h);
                    assert!((v - mid.qd[j]).abs() < 1e-5, "{traj:?} v");
                    assert!((a - mid.qdd[j]).abs() < 1e-3, "{traj:?} a");
                }
            }
        }
    }
}

/// A recorded passive-part pattern (time, position), looped over its length: a natural
/// cubic spline gives position and its first three derivatives.
#[derive(Clone, Debug, PartialEq)]
pub struct RecordedPattern {
    spline: CubicSpline,
}

impl RecordedPattern {
    pub fn new(time_s: &[f64], x_m: &[f64]) -> Result<Self, SplineError> {
        Ok(Self {
            spline: CubicSpline::natural(time_s, x_m)?,
        })
    }

    pub fn period_s(&self) -> f64 {
        self.spline.end() - self.spline.start()
    }

    pub fn setpoint(&self, t: f64) -> PassiveSetpoint {
        let period = self.period_s();
        let local = if period > 0.0 {
            t.rem_euclid(period)
        } else {
            0.0
        };
        let d = self.spline.evaluate(self.spline.start() + local);
        PassiveSetpoint {
            x_m: d.value,
            v_m_per_s: d.first,
            a_m_per_s2: d.second,
            jerk_m_per_s3: d.third,
        }
    }
}
