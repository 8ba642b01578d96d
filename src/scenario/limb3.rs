//! Offline closed-loop runs of the limb robot at the engine's 1 kHz tick: the seed's Run mode
//! (replay a trajectory under a chosen load and controller) and its reference-torque procedure.

use nalgebra::Vector2;
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::control::limb3::{Limb3ControlInput, Limb3Controller, Limb3ControllerConfig};
use crate::control::metrics::{ErrorAccumulator, Limb3Metrics, PeakTracker};
use crate::control::signals::Limb3Signals;
use crate::control::trajectory::Limb3Trajectory;
use crate::control::velocity::FilteredDerivative;
use crate::device::sim::limb3::{interaction_torque, Limb3Sim, Limb3SimConfig, SimError};
use crate::model::limb3::{Limb3, Limb3Params};

pub const DEFAULT_TICK_HZ: f64 = 1000.0;

/// Cut-off of the joint-speed estimate from encoder angles. 40 Hz keeps the quantisation
/// noise of the 160 000-count hip encoder under 0.01 rad/s while lagging a 0.25 Hz motion
/// by less than a degree of phase.
pub const VELOCITY_CUTOFF_HZ: f64 = 40.0;

#[derive(Debug, Error)]
pub enum ScenarioError {
    #[error(transparent)]
    Sim(#[from] SimError),
    #[error("the reference torque table is empty")]
    EmptyReference,
    #[error("reference torque: time must increase strictly at row {0}")]
    ReferenceNotMonotone(usize),
    #[error("reference torque: every torque must be a finite number")]
    ReferenceNotFinite,
}

/// The reference run's torques, indexed by time: `tau_r` is the interaction torque `tau_R`
/// the PFFC force loop tracks (eq. 14), `tau_joint` the total joint torque (drive plus
/// interaction) that loaded runs are compared with.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ReferenceTorque {
    pub time_s: Vec<f64>,
    pub tau_r_nm: Vec<[f64; 3]>,
    pub tau_joint_nm: Vec<[f64; 3]>,
}

impl ReferenceTorque {
    pub const CSV_HEADER: [&'static str; 7] = [
        "t",
        "tau_r_hip",
        "tau_r_knee",
        "tau_r_ankle",
        "tau_joint_hip",
        "tau_joint_knee",
        "tau_joint_ankle",
    ];

    pub fn validate(&self) -> Result<(), ScenarioError> {
        if self.time_s.is_empty()
            || self.tau_r_nm.len() != self.time_s.len()
            || self.tau_joint_nm.len() != self.time_s.len()
        {
            return Err(ScenarioError::EmptyReference);
        }
        for i in 1..self.time_s.len() {
            if self.time_s[i].partial_cmp(&self.time_s[i - 1]) != Some(std::cmp::Ordering::Greater)
            {
                return Err(ScenarioError::ReferenceNotMonotone(i));
            }
        }
        let finite = |rows: &[[f64; 3]]| rows.iter().flatten().all(|v| v.is_finite());
        if !finite(&self.tau_r_nm) || !finite(&self.tau_joint_nm) {
            return Err(ScenarioError::ReferenceNotFinite);
        }
        Ok(())
    }

    /// Appends one tick of a run (the seed's Set 2 keeps these from the unloaded run).
    pub fn push_sample(&mut self, s: &Limb3Sample) {
        self.time_s.push(s.t);
        self.tau_r_nm.push(s.limb.tau_h);
        self.tau_joint_nm.push(s.tau_joint);
    }

    /// Linear interpolation, held at the ends. `hint` is the index found last time, so a
    /// forward replay costs O(1) per tick.
    pub fn at(&self, t: f64, hint: &mut usize) -> ([f64; 3], [f64; 3]) {
        let n = self.time_s.len();
        if n == 0 {
            return ([0.0; 3], [0.0; 3]);
        }
        let mut i = (*hint).min(n - 1);
        if self.time_s[i] > t {
            i = 0;
        }
        while i + 1 < n && self.time_s[i + 1] <= t {
            i += 1;
        }
        *hint = i;
        if i + 1 >= n || t <= self.time_s[0] {
            let k = if t <= self.time_s[0] { 0 } else { n - 1 };
            return (self.tau_r_nm[k], self.tau_joint_nm[k]);
        }
        let w = (t - self.time_s[i]) / (self.time_s[i + 1] - self.time_s[i]);
        let lerp = |a: &[f64; 3], b: &[f64; 3]| -> [f64; 3] {
            std::array::from_fn(|j| a[j] + w * (b[j] - a[j]))
        };
        (
            lerp(&self.tau_r_nm[i], &self.tau_r_nm[i + 1]),
            lerp(&self.tau_joint_nm[i], &self.tau_joint_nm[i + 1]),
        )
    }
}

#[derive(Clone, Debug)]
pub struct Limb3Scenario {
    pub controller: Limb3ControllerConfig,
    pub trajectory: Limb3Trajectory,
    pub duration_s: f64,
    /// The controller's nominal model.
    pub model: Limb3Params,
    pub sim: Limb3SimConfig,
    pub reference: Option<ReferenceTorque>,
    pub tick_hz: f64,
}

impl Limb3Scenario {
    pub fn new(
        controller: Limb3ControllerConfig,
        trajectory: Limb3Trajectory,
        duration_s: f64,
    ) -> Self {
        Self {
            controller,
            trajectory,
            duration_s,
            model: Limb3Params::default(),
            sim: Limb3SimConfig::default(),
            reference: None,
            tick_hz: DEFAULT_TICK_HZ,
        }
    }
}

/// One tick, SI units; per-joint arrays are hip, knee, ankle.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Limb3Sample {
    pub t: f64,
    pub limb: Limb3Signals,
    /// Total joint torque, drive plus interaction: what the reference run is compared on.
    pub tau_joint: [f64; 3],
    /// Largest force magnitude at any cuff.
    pub interaction_force: f64,
}

impl Limb3Sample {
    /// Column groups of the CSV, each followed by `_hip`, `_knee`, `_ankle`.
    pub const CSV_GROUPS: [&'static str; 9] = [
        "q_set",
        "q",
        "e",
        "tau",
        "tau_position",
        "tau_force",
        "tau_h",
        "tau_ref",
        "tau_joint",
    ];

    pub fn csv_header() -> Vec<String> {
        let mut h = vec!["t".to_string()];
        for g in Self::CSV_GROUPS {
            for j in crate::model::limb3::JOINT_NAMES {
                h.push(format!("{g}_{j}"));
            }
        }
        h.push("interaction_force".to_string());
        h
    }

    pub fn csv_record(&self) -> Vec<f64> {
        let mut r = Vec::with_capacity(29);
        r.push(self.t);
        let l = &self.limb;
        for group in [
            &l.q_set,
            &l.q,
            &l.e,
            &l.tau,
            &l.tau_position,
            &l.tau_force,
            &l.tau_h,
            &l.tau_ref,
            &self.tau_joint,
        ] {
            r.extend_from_slice(group);
        }
        r.push(self.interaction_force);
        r
    }
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Limb3Summary {
    pub controller: &'static str,
    #[serde(flatten)]
    pub metrics: Limb3Metrics,
}

/// Runs the scenario; `on_sample` sees every tick. The robot starts on the trajectory, at
/// rest where the trajectory is.
pub fn run_limb3(
    scenario: &Limb3Scenario,
    mut on_sample: impl FnMut(&Limb3Sample),
) -> Result<Limb3Summary, ScenarioError> {
    if let Some(r) = &scenario.reference {
        r.validate()?;
    }
    let dt = 1.0 / scenario.tick_hz;
    let ticks = (scenario.duration_s * scenario.tick_hz).round() as u64;
    let start = scenario.trajectory.setpoint(0.0);
    let mut sim = Limb3Sim::new(
        scenario.sim.clone(),
        Some(&scenario.trajectory),
        start.q,
        start.qd,
    )?;
    let model = Limb3::new(scenario.model);
    let cuffs = scenario.sim.cuffs;
    let mut ctrl = Limb3Controller::new(scenario.controller, model, scenario.sim.drive_limits);
    let mut speed = FilteredDerivative::<3>::new(VELOCITY_CUTOFF_HZ);
    speed.reset(sim.sense().angle_rad, start.qd);

    let mut errors = ErrorAccumulator::<3>::default();
    let mut force_peak = PeakTracker::<1>::default();
    let mut torque_peak = PeakTracker::<3>::default();
    let mut torque_error = PeakTracker::<3>::default();
    let mut hint = 0;

    for k in 0..ticks {
        let t = k as f64 * dt;
        let sensors = sim.sense();
        let qd = if k == 0 {
            speed.value()
        } else {
            speed.update(sensors.angle_rad, dt)
        };
        let tau_h = interaction_torque(&model, &cuffs, &sensors);
        let setpoint = scenario.trajectory.setpoint(t);
        let (tau_ref, tau_joint_ref) = match &scenario.reference {
            Some(r) => {
                let (a, b) = r.at(t, &mut hint);
                (a, Some(b))
            }
            None => ([0.0; 3], None),
        };
        let out = ctrl.step(&Limb3ControlInput {
            setpoint,
            q: sensors.angle_rad,
            qd,
            tau_h,
            tau_ref,
            dt,
        });
        sim.step(out.tau, dt);

        let e: [f64; 3] = std::array::from_fn(|j| setpoint.q[j] - sensors.angle_rad[j]);
        let tau_joint: [f64; 3] = std::array::from_fn(|j| out.tau[j] + tau_h[j]);
        let interaction_force = sensors
            .cuff_force_n
            .iter()
            .map(|f| Vector2::from(*f).norm())
            .fold(0.0, f64::max);
        errors.add(e, dt);
        force_peak.add([interaction_force]);
        torque_peak.add(out.tau);
        if let Some(r) = tau_joint_ref {
            torque_error.add(std::array::from_fn(|j| tau_joint[j] - r[j]));
        }
        on_sample(&Limb3Sample {
            t,
            limb: Limb3Signals {
                q_set: setpoint.q,
                q: sensors.angle_rad,
                e,
                tau: out.tau,
                tau_position: out.tau_position,
                tau_force: out.tau_force,
                tau_h,
                tau_ref,
            },
            tau_joint,
            interaction_force,
        });
    }
    Ok(Limb3Summary {
        controller: scenario.controller.name(),
        metrics: Limb3Metrics {
            // Counted, not summed: a sum of 60 000 dt drifts in the last digits.
            duration_s: errors.samples() as f64 * dt,
            ise_rad2_s: errors.ise(),
            rms_error_rad: errors.rms(),
            peak_error_rad: errors.peak(),
            peak_interaction_force_n: force_peak.peak()[0],
            peak_torque_error_nm: scenario.reference.as_ref().map(|_| torque_error.peak()),
            peak_torque_nm: torque_peak.peak(),
        },
    })
}

/// Runs `scenario` and keeps what the seed's Set 2 keeps: the reference torques per tick.
pub fn record_reference(
    scenario: &Limb3Scenario,
) -> Result<(Limb3Summary, ReferenceTorque), ScenarioError> {
    let mut reference = ReferenceTorque::default();
    let summary = run_limb3(scenario, |s| reference.push_sample(s))?;
    Ok((summary, reference))
}
