//! The simulated BWS unit: eq. (1) integrated by RK4 with the motor torque held over each
//! control period (zero-order hold, as a digital drive does).
//!
//! Why the control law runs at 20 kHz or more: with Table 2's gains the loop's fast pole sits
//! near `(k_a + I_Z lambda_a) / I_Z`, about 1.7e4 1/s, so a law held over 1 ms diverges
//! (`shared/design/models.md`, tested in `tests/bws_closed_loop.rs`). The open-loop plant is
//! slow (its fastest mode is the chair on the spring, about 96 rad/s), so one RK4 step per
//! 50 us control period is already accurate to 1e-9 against the exact discretisation.

use nalgebra::{Matrix4, Vector4};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use super::integrator::rk4_step;
use crate::device::BwsSensors;
use crate::model::bws::{BwsParams, BwsState};

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct BwsSimConfig {
    /// The true plant.
    pub plant: BwsParams,
    /// RK4 steps per control period.
    pub substeps: u32,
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
            substeps: 1,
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
    /// Eq. (1) as `z' = A z + B M_Z + E` for the support force it was built for; rebuilt
    /// only when the force changes, so a step costs multiplications, not divisions.
    linear: (f64, Matrix4<f64>, Vector4<f64>, Vector4<f64>),
    rng: ChaCha8Rng,
}

impl BwsSim {
    pub fn new(config: BwsSimConfig, initial: BwsState) -> Self {
        let (a, b, e) = config.plant.linear_system(0.0);
        Self {
            rng: ChaCha8Rng::seed_from_u64(config.seed),
            config,
            state: initial,
            time_s: 0.0,
            support_force_n: 0.0,
            linear: (0.0, a, b, e),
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
        if self.linear.0 != support_force_n {
            let (a, b, e) = self.config.plant.linear_system(support_force_n);
            self.linear = (support_force_n, a, b, e);
        }
        let (_, a, b, e) = self.linear;
        let input = b * motor_torque_nm + e;
        let n = self.config.substeps.max(1);
        let h = dt / f64::from(n);
        let mut y: [f64; 4] = self.state.to_vector().into();
        for k in 0..n {
            y = rk4_step(self.time_s + f64::from(k) * h, &y, h, |_, y: &[f64; 4]| {
                (a * Vector4::from(*y) + input).into()
            });
        }
        self.state = BwsState::from_vector(&Vector4::from(y));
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
