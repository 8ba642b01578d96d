//! The simulated BWS unit: eq. (1) with the motor torque held over each control period
//! (zero-order hold, as a digital drive does).
//!
//! Integrator: eq. (1) is linear with constant coefficients for a given support force, so
//! under a held torque its exact solution over a step is `z+ = Phi z + Gamma M_Z + gamma`,
//! with `Phi = exp(A h)` and the input matrices from the exponential of the augmented system.
//! That is better than any Runge-Kutta scheme (exact up to rounding at any step) and costs one
//! 4x4 product per step; the matrices are rebuilt only when the force or the step changes.
//! `tests/bws_closed_loop.rs` checks it against an independent fine-step RK4 integration.
//!
//! Why the control law runs at 20 kHz or more: with Table 2's gains the loop's fast pole sits
//! near `(k_a + I_Z lambda_a) / I_Z`, about 1.7e4 1/s, so a law held over 1 ms diverges
//! (`shared/design/models.md`, tested in `tests/bws_closed_loop.rs`).

use nalgebra::{Matrix4, Matrix6, Vector4};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::device::BwsSensors;
use crate::model::bws::{BwsParams, BwsState};

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct BwsSimConfig {
    /// The true plant.
    pub plant: BwsParams,
    pub seed: u64,
    /// Sensor noise (standard deviations). The seed measures every coordinate (encoder,
    /// LVDT) and its simulation assumes exact measurements, so the default is zero.
    pub angle_noise_rad: f64,
    pub position_noise_m: f64,
    pub force_noise_n: f64,
}

impl Default for BwsSimConfig {
    fn default() -> Self {
        Self {
            plant: BwsParams::default(),
            seed: 1,
            angle_noise_rad: 0.0,
            position_noise_m: 0.0,
            force_noise_n: 0.0,
        }
    }
}

impl BwsSimConfig {
    /// A documented mismatch for robustness runs: series damping 15 % and stiffness 5 % off
    /// Table 1, twice the motor's friction, and sensor noise of a real bench (1 um LVDT,
    /// 0.1 mrad encoder, 0.5 N load cell).
    pub fn mismatched() -> Self {
        let mut c = Self::default();
        c.plant.spring_damping *= 1.15;
        c.plant.spring_stiffness_n_per_m *= 0.95;
        c.plant.motor_damping *= 2.0;
        c.angle_noise_rad = 1e-4;
        c.position_noise_m = 1e-6;
        c.force_noise_n = 0.5;
        c
    }
}

pub struct BwsSim {
    config: BwsSimConfig,
    state: BwsState,
    time_s: f64,
    support_force_n: f64,
    /// The exact step for the (support force, step) it was built for.
    discrete: Option<DiscreteStep>,
    rng: ChaCha8Rng,
}

impl BwsSim {
    pub fn new(config: BwsSimConfig, initial: BwsState) -> Self {
        Self {
            rng: ChaCha8Rng::seed_from_u64(config.seed),
            config,
            state: initial,
            time_s: 0.0,
            support_force_n: 0.0,
            discrete: None,
        }
    }

    pub fn state(&self) -> BwsState {
        self.state
    }

    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    /// Holds motor torque `M_Z` and support load `F` for `dt`.
    pub fn step(&mut self, motor_torque_nm: f64, support_force_n: f64, dt: f64) {
        self.support_force_n = support_force_n;
        let stale = self
            .discrete
            .as_ref()
            .is_none_or(|d| d.support_force_n != support_force_n || d.dt != dt);
        if stale {
            self.discrete = Some(DiscreteStep::new(&self.config.plant, support_force_n, dt));
        }
        if let Some(d) = &self.discrete {
            let z =
                d.phi * self.state.to_vector() + d.gamma_torque * motor_torque_nm + d.gamma_force;
            self.state = BwsState::from_vector(&z);
        }
        self.time_s += dt;
    }

    pub fn sense(&mut self) -> BwsSensors {
        let c = &self.config;
        let s = self.state;
        let mut noise = |sigma: f64| -> f64 {
            if sigma > 0.0 {
                let n: f64 = StandardNormal.sample(&mut self.rng);
                n * sigma
            } else {
                0.0
            }
        };
        let (an, pn, fnoise) = (c.angle_noise_rad, c.position_noise_m, c.force_noise_n);
        BwsSensors {
            time_s: self.time_s,
            phi_rad: s.phi_rad + noise(an),
            phi_rad_per_s: s.phi_rad_per_s + noise(an * 100.0),
            x_m: s.x_m + noise(pn),
            x_m_per_s: s.x_m_per_s + noise(pn * 100.0),
            support_force_n: c.plant.support_force_n(&s) + noise(fnoise),
        }
    }
}

/// Zero-order-hold discretisation of eq. (1) for one support force and step.
#[derive(Clone, Copy, Debug)]
struct DiscreteStep {
    support_force_n: f64,
    dt: f64,
    phi: Matrix4<f64>,
    gamma_torque: Vector4<f64>,
    gamma_force: Vector4<f64>,
}

impl DiscreteStep {
    fn new(plant: &BwsParams, support_force_n: f64, dt: f64) -> Self {
        let (a, b, e) = plant.linear_system(support_force_n);
        // exp([[A, B, E], [0, 0, 0]] h) holds Phi and both input integrals.
        let mut augmented = Matrix6::zeros();
        augmented.fixed_view_mut::<4, 4>(0, 0).copy_from(&a);
        augmented.fixed_view_mut::<4, 1>(0, 4).copy_from(&b);
        augmented.fixed_view_mut::<4, 1>(0, 5).copy_from(&e);
        let m = (augmented * dt).exp();
        Self {
            support_force_n,
            dt,
            phi: m.fixed_view::<4, 4>(0, 0).into_owned(),
            gamma_torque: m.fixed_view::<4, 1>(0, 4).into_owned(),
            gamma_force: m.fixed_view::<4, 1>(0, 5).into_owned(),
        }
    }
}
