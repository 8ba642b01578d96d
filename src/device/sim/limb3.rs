//! The simulated limb robot: the true plant (which differs from the controller's nominal
//! model), RK4 sub-steps inside each control tick, quantised encoders, noisy saturating load
//! cells, saturating drives and scripted external loads.
//!
//! Sub-steps: the stiffest term is the friction slope at rest, `T_m / v_eps`, acting through
//! `M^-1` (whose smallest eigenvalue, about 8e-4 kg m^2, is mostly the foot): over the gait
//! the largest eigenvalue of `M^-1 dF/dq'` on the mismatched plant is 7.6e3 1/s, so a tick in
//! which any joint is near rest takes 4 sub-steps (h = 250 us, |lambda h| = 1.9, inside RK4's
//! stability interval of 2.78).
//! The slope falls as `(1 + (q'/v_eps)^2)^(-3/2)`: beyond 4 `v_eps` it is 1.4 % of its peak
//! (about 1e2 1/s) and the plant's other time constants are tens of ms, so a tick in which
//! every joint is moving, and stays moving over the tick, takes one RK4 step. The rule depends
//! on the state only, so runs stay deterministic; tests check it against 16 fixed sub-steps.

use nalgebra::{Matrix3, Vector2, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};
use thiserror::Error;

use super::disturbance::{Disturbance, DisturbanceSpec};
use super::integrator::rk4_step;
use crate::control::limb3::DriveLimits;
use crate::control::trajectory::Limb3Trajectory;
use crate::device::Limb3Sensors;
use crate::model::limb3::{Limb3, Limb3Params, LinkPoint, Pose};
use crate::model::STANDARD_GRAVITY;

#[derive(Debug, Error, PartialEq)]
pub enum SimError {
    #[error("link {index}: {what} must be a positive finite number")]
    BadLink { index: usize, what: &'static str },
    #[error("disturbance {index}: link {link} does not exist (0 hip, 1 knee, 2 ankle)")]
    BadDisturbanceLink { index: usize, link: usize },
    #[error("disturbance {index}: a guiding hand needs a target trajectory")]
    HandWithoutTarget { index: usize },
    #[error("{0} must be positive")]
    NotPositive(&'static str),
}

/// Everything that defines a simulated limb robot.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Limb3SimConfig {
    /// The true plant, deliberately not the controller's nominal model.
    pub plant: Limb3Params,
    /// Where each link's load cell (and any load on that link) sits.
    pub cuffs: [LinkPoint; 3],
    /// Output encoder resolution, Table 2 ("motor speed after gear").
    pub encoder_counts_per_rev: [f64; 3],
    /// Table 2: 10 / 5 / 5 kg load cells.
    pub load_cell_full_scale_n: [f64; 3],
    /// Standard deviation of each load cell's noise, per axis.
    pub load_cell_noise_n: [f64; 3],
    pub drive_limits: DriveLimits,
    /// RK4 sub-steps per control tick while any joint is near rest (friction is stiff).
    pub substeps: u32,
    /// RK4 sub-steps per tick while every joint moves faster than the friction's stiff zone.
    pub substeps_moving: u32,
    pub seed: u64,
    pub disturbances: Vec<DisturbanceSpec>,
}

impl Default for Limb3SimConfig {
    fn default() -> Self {
        Self {
            plant: default_plant_mismatch(),
            cuffs: [
                LinkPoint {
                    link: 0,
                    distance_m: 0.20,
                },
                LinkPoint {
                    link: 1,
                    distance_m: 0.20,
                },
                LinkPoint {
                    link: 2,
                    distance_m: 0.12,
                },
            ],
            encoder_counts_per_rev: [160_000.0, 920_200.0, 920_200.0],
            load_cell_full_scale_n: [
                10.0 * STANDARD_GRAVITY,
                5.0 * STANDARD_GRAVITY,
                5.0 * STANDARD_GRAVITY,
            ],
            // About 0.05 % of full scale, typical of a strain-gauge cell on a 24-bit ADC.
            load_cell_noise_n: [0.05, 0.025, 0.025],
            drive_limits: DriveLimits::default(),
            substeps: 8,
            substeps_moving: 1,
            seed: 1,
            disturbances: Vec::new(),
        }
    }
}

/// The documented default mismatch between the real limb and the nominal model: links 8 %,
/// 5 % and 10 % heavier (cuffs, straps, cabling the CAD model leaves out) and friction 30 %
/// higher than assumed; lengths are as built.
pub fn default_plant_mismatch() -> Limb3Params {
    let mut p = Limb3Params::default();
    for (link, factor) in p.links.iter_mut().zip([1.08, 1.05, 1.10]) {
        link.mass_kg *= factor;
        link.inertia_kgm2 *= factor;
    }
    for f in p.friction.iter_mut() {
        *f = f.scaled(1.3);
    }
    p
}

/// Largest `|lambda h|` allowed per RK4 sub-step (its real-axis stability limit is 2.78).
const RK4_STEP_BUDGET: f64 = 1.9;

pub struct Limb3Sim {
    config: Limb3SimConfig,
    plant: Limb3,
    disturbances: Vec<Disturbance>,
    /// Hanging masses at each cuff (already part of `plant`); the load cell feels their
    /// weight and inertia.
    payload_kg: [f64; 3],
    q: Vector3<f64>,
    /// Sines and cosines of `q`, shared by the sensors and the sub-step rule.
    pose: Pose,
    qd: Vector3<f64>,
    qdd: Vector3<f64>,
    time_s: f64,
    applied_torque_nm: [f64; 3],
    /// RK4 sub-steps taken so far (the cost of the run, for diagnostics).
    substeps_taken: u64,
    rng: ChaCha8Rng,
}

impl Limb3Sim {
    /// A robot at rest or moving with `(q0, qd0)`; `target` is what a guiding hand follows.
    pub fn new(
        config: Limb3SimConfig,
        target: Option<&Limb3Trajectory>,
        q0: [f64; 3],
        qd0: [f64; 3],
    ) -> Result<Self, SimError> {
        validate(&config)?;
        let mut plant_params = config.plant;
        let mut payload_kg = [0.0; 3];
        let mut disturbances = Vec::new();
        for (index, spec) in config.disturbances.iter().enumerate() {
            if let DisturbanceSpec::HangingMass { link, mass_kg } = spec {
                payload_kg[*link] += mass_kg;
                let at = config.cuffs[*link].distance_m;
                plant_params.links[*link] = plant_params.links[*link].with_point_mass(*mass_kg, at);
            } else {
                disturbances.push(
                    Disturbance::prepare(spec, target)
                        .ok_or(SimError::HandWithoutTarget { index })?,
                );
            }
        }
        let rng = ChaCha8Rng::seed_from_u64(config.seed);
        let mut sim = Self {
            plant: Limb3::new(plant_params),
            config,
            disturbances,
            payload_kg,
            q: Vector3::from(q0),
            pose: Pose::new(&Vector3::from(q0)),
            qd: Vector3::from(qd0),
            qdd: Vector3::zeros(),
            time_s: 0.0,
            applied_torque_nm: [0.0; 3],
            substeps_taken: 0,
            rng,
        };
        sim.qdd = sim.acceleration(0.0, &sim.q.clone(), &sim.qd.clone());
        Ok(sim)
    }

    pub fn config(&self) -> &Limb3SimConfig {
        &self.config
    }

    /// Guiding hands take hold now (following their target from its time 0) or let go.
    pub fn engage_hands(&mut self, engaged: bool) {
        let now = self.time_s;
        for d in &mut self.disturbances {
            d.engage_hand(engaged, now, &self.q);
        }
    }

    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    /// True (unquantised) state, for analysis.
    pub fn state(&self) -> ([f64; 3], [f64; 3]) {
        (self.q.into(), self.qd.into())
    }

    /// RK4 sub-steps taken since the start.
    pub fn substeps_taken(&self) -> u64 {
        self.substeps_taken
    }

    /// Torque the drives actually produced in the last step (after saturation).
    pub fn applied_torque_nm(&self) -> [f64; 3] {
        self.applied_torque_nm
    }

    /// Holds the drive command for `dt` and integrates the plant over it.
    pub fn step(&mut self, torque_command_nm: [f64; 3], dt: f64) {
        let (tau, _) = self.config.drive_limits.clamp(torque_command_nm);
        self.applied_torque_nm = tau;
        let n = self.substeps_for(dt);
        self.substeps_taken += u64::from(n);
        let h = dt / f64::from(n);
        let mut y = [
            self.q[0], self.q[1], self.q[2], self.qd[0], self.qd[1], self.qd[2],
        ];
        let mut before_last = y;
        for k in 0..n {
            let t0 = self.time_s + f64::from(k) * h;
            before_last = y;
            y = rk4_step(t0, &y, h, |t, y| {
                let q = Vector3::new(y[0], y[1], y[2]);
                let qd = Vector3::new(y[3], y[4], y[5]);
                let qdd = self.acceleration_with(t, &q, &qd, &tau);
                [y[3], y[4], y[5], qdd[0], qdd[1], qdd[2]]
            });
        }
        self.time_s += dt;
        self.q = Vector3::new(y[0], y[1], y[2]);
        self.pose = Pose::new(&self.q);
        self.qd = Vector3::new(y[3], y[4], y[5]);
        // The mean acceleration over the last sub-step (exactly RK4's weighted stage average):
        // what a sampled sensor sees, and one dynamics evaluation cheaper than the endpoint.
        self.qdd = Vector3::new(
            (y[3] - before_last[3]) / h,
            (y[4] - before_last[4]) / h,
            (y[5] - before_last[5]) / h,
        );
    }

    /// See the module notes: many sub-steps only while the friction is stiff.
    fn substeps_for(&self, dt: f64) -> u32 {
        // Upper bound on the largest eigenvalue of M^-1 dF/dq' over the tick: the trace of
        // M^-1 K with K the friction slopes at the slowest speed each joint can reach.
        let minv = self
            .plant
            .mass_matrix_at(&self.pose)
            .try_inverse()
            .unwrap_or_else(Matrix3::identity);
        let mut lambda = 0.0;
        for j in 0..3 {
            let f = &self.config.plant.friction[j];
            if f.regularisation_rad_per_s <= 0.0 {
                continue;
            }
            let slowest = (self.qd[j].abs() - self.qdd[j].abs() * dt).max(0.0);
            let u = slowest / f.regularisation_rad_per_s;
            // d/dq' of T_m sigma(q'/v_eps): T_m / v_eps (1 + u^2)^(-3/2).
            let x = 1.0 + u * u;
            let slope =
                f.static_nm / f.regularisation_rad_per_s / (x * x.sqrt()) + f.viscous_nms_per_rad;
            lambda += minv[(j, j)] * slope;
        }
        let needed = (lambda * dt / RK4_STEP_BUDGET).ceil() as u32;
        needed.clamp(
            self.config.substeps_moving.max(1),
            self.config.substeps.max(1),
        )
    }

    fn acceleration(&self, t: f64, q: &Vector3<f64>, qd: &Vector3<f64>) -> Vector3<f64> {
        self.acceleration_with(t, q, qd, &self.applied_torque_nm)
    }

    fn acceleration_with(
        &self,
        t: f64,
        q: &Vector3<f64>,
        qd: &Vector3<f64>,
        tau: &[f64; 3],
    ) -> Vector3<f64> {
        let forces = self.disturbance_forces(t, q, qd);
        // M is positive definite for validated parameters; zero acceleration is the fallback.
        self.plant
            .forward_dynamics_with_forces(q, qd, &Vector3::from(*tau), &self.config.cuffs, &forces)
            .unwrap_or_else(Vector3::zeros)
    }

    fn disturbance_forces(&self, t: f64, q: &Vector3<f64>, qd: &Vector3<f64>) -> [Vector2<f64>; 3] {
        let mut forces = [Vector2::zeros(); 3];
        for d in &self.disturbances {
            d.add_forces(&self.plant, &self.config.cuffs, t, q, qd, &mut forces);
        }
        forces
    }

    /// External force on each cuff now, base frame: scripted forces plus the reaction of any
    /// hanging mass, `m (g - a_cuff)`.
    pub fn cuff_forces_n(&self) -> [Vector2<f64>; 3] {
        self.cuff_forces_at(&self.pose)
    }

    fn cuff_forces_at(&self, pose: &Pose) -> [Vector2<f64>; 3] {
        let mut forces = self.disturbance_forces(self.time_s, &self.q, &self.qd);
        let g = Vector2::from(self.config.plant.gravity_mps2);
        for (i, cuff) in self.config.cuffs.iter().enumerate() {
            if self.payload_kg[i] > 0.0 {
                let a = self.plant.point_jacobian_at(pose, *cuff) * self.qdd
                    + self.plant.point_acceleration_bias_at(pose, &self.qd, *cuff);
                forces[i] += self.payload_kg[i] * (g - a);
            }
        }
        forces
    }

    /// What the hardware would report now.
    pub fn sense(&mut self) -> Limb3Sensors {
        let mut angle_rad = [0.0; 3];
        for (j, a) in angle_rad.iter_mut().enumerate() {
            let step = std::f64::consts::TAU / self.config.encoder_counts_per_rev[j];
            *a = (self.q[j] / step).round() * step;
        }
        let pose = self.pose;
        let forces = self.cuff_forces_at(&pose);
        let mut cuff_force_n = [[0.0; 2]; 3];
        for i in 0..3 {
            let (s, c) = pose.link_sin_cos(i);
            let f = forces[i];
            let local = [c * f[0] + s * f[1], -s * f[0] + c * f[1]];
            let fs = self.config.load_cell_full_scale_n[i];
            for (axis, value) in local.iter().enumerate() {
                let noise: f64 = StandardNormal.sample(&mut self.rng);
                cuff_force_n[i][axis] =
                    (value + noise * self.config.load_cell_noise_n[i]).clamp(-fs, fs);
            }
        }
        Limb3Sensors {
            time_s: self.time_s,
            angle_rad,
            cuff_force_n,
        }
    }

    /// The plant as simulated (nominal parameters plus mismatch plus payloads).
    pub fn plant(&self) -> &Limb3 {
        &self.plant
    }
}

/// Interaction torques `tau_h = sum_i J_i^T R(phi_i) f_i` from load-cell readings in link
/// frames, computed with the controller's model and the measured angles.
pub fn interaction_torque(
    model: &Limb3,
    cuffs: &[LinkPoint; 3],
    sensors: &Limb3Sensors,
) -> [f64; 3] {
    model
        .joint_torques_from_link_forces(
            &Vector3::from(sensors.angle_rad),
            cuffs,
            &sensors.cuff_force_n,
        )
        .into()
}

fn validate(config: &Limb3SimConfig) -> Result<(), SimError> {
    for (index, link) in config.plant.links.iter().enumerate() {
        let positive = |v: f64| v.is_finite() && v > 0.0;
        if !positive(link.mass_kg) {
            return Err(SimError::BadLink {
                index,
                what: "mass",
            });
        }
        if !positive(link.length_m) {
            return Err(SimError::BadLink {
                index,
                what: "length",
            });
        }
        if !positive(link.inertia_kgm2) {
            return Err(SimError::BadLink {
                index,
                what: "inertia",
            });
        }
    }
    if config.substeps == 0 || config.substeps_moving == 0 {
        return Err(SimError::NotPositive("substeps"));
    }
    for (index, d) in config.disturbances.iter().enumerate() {
        let link = match d {
            DisturbanceSpec::HangingMass { link, .. }
            | DisturbanceSpec::ConstantForce { link, .. }
            | DisturbanceSpec::HandPushes { link, .. } => *link,
            DisturbanceSpec::GuidingHand { .. } => 0,
        };
        if link > 2 {
            return Err(SimError::BadDisturbanceLink { index, link });
        }
    }
    Ok(())
}
