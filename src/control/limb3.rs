//! Joint controllers for the limb robot: the seed's PFFC (eqs. 10-14) and the two baselines it
//! is compared with, pure PID on the joint error and gravity-compensated PD (eq. 5).
//!
//! Saturation: every controller clamps its output to the drives' torque limits (the simulated
//! and real drives saturate there anyway; clamping here makes the logged torque the applied
//! one). Anti-windup: integrators use conditional integration, i.e. an integrator is frozen
//! while the output it feeds is saturated and its input would push further into the limit, and
//! its contribution is bounded by the torque limit, so leaving saturation is immediate.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use super::trajectory::JointSetpoint;
use super::velocity::FilteredDerivative;
use crate::model::limb3::Limb3;

/// Peak output torque of each drive, Nm. Defaults: the geared 100 W / 50 W / 50 W motors of
/// the seed's Table 2 at 12 V, with margin over the worst-case gravity load of the limb
/// (about 5 / 1.6 / 0.14 Nm) plus a 5 N payload.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct DriveLimits {
    pub torque_nm: [f64; 3],
}

impl Default for DriveLimits {
    fn default() -> Self {
        Self {
            torque_nm: [15.0, 8.0, 4.0],
        }
    }
}

impl DriveLimits {
    pub fn clamp(&self, tau: [f64; 3]) -> ([f64; 3], [bool; 3]) {
        let mut out = tau;
        let mut saturated = [false; 3];
        for j in 0..3 {
            let lim = self.torque_nm[j];
            if !out[j].is_finite() {
                // A non-finite command never reaches a drive: zero torque is the safe value.
                out[j] = 0.0;
                saturated[j] = true;
            } else if out[j].abs() > lim {
                out[j] = out[j].clamp(-lim, lim);
                saturated[j] = true;
            }
        }
        (out, saturated)
    }
}

/// What a controller sees in one tick.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Limb3ControlInput {
    pub setpoint: JointSetpoint,
    /// Measured (encoder) angles.
    pub q: [f64; 3],
    /// Estimated joint speeds.
    pub qd: [f64; 3],
    /// Interaction torques `tau_h` from the load cells, `J^T F`.
    pub tau_h: [f64; 3],
    /// Reference interaction torques `tau_R` recorded in the unloaded run.
    pub tau_ref: [f64; 3],
    pub dt: f64,
}

/// Command and its parts, all in Nm at the joints.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Limb3ControlOutput {
    /// Saturated command sent to the drives.
    pub tau: [f64; 3],
    /// Position-loop part (`K1 u_p` for PFFC, the whole law for the baselines).
    pub tau_position: [f64; 3],
    /// Force-loop part `K2 u_f` (PFFC only).
    pub tau_force: [f64; 3],
    /// Gravity compensation inside the position part.
    pub tau_gravity: [f64; 3],
    pub saturated: [bool; 3],
}

/// PFFC gains in SI. The seed's trial values (K_p 0.1-0.25, K_D 2, w_p 0.1-0.8) are in the
/// prototype's firmware units; these defaults come from the same sweep procedure run on the
/// model (`rehab-console experiments`). `w_p` is dimensionless in SI, so the seed's choice
/// of 0.8 carries over. `w_I` is small: a load the drives cannot change (a hanging mass)
/// makes `tau_R - tau_h` constant, and its integral then ramps for as long as the session
/// lasts (at 0.01 /s a 0.8 Nm load adds 0.5 Nm after a minute). `w_D` is small because the
/// load cells are noisy and a hanging mass feeds its inertia back through the derivative
/// (at 0.02 s the 500 g run goes unstable).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct PffcGains {
    /// Weight of the position loop, eq. (10).
    pub k1: f64,
    /// Weight of the force loop, eq. (10).
    pub k2: f64,
    /// `K_q`, Nm/rad.
    pub kq: [f64; 3],
    /// `K_d`, Nm s/rad.
    pub kd: [f64; 3],
    /// `w_p`, dimensionless.
    pub wp: [f64; 3],
    /// `w_I`, 1/s.
    pub wi: [f64; 3],
    /// `w_D`, s.
    pub wd: [f64; 3],
    /// Cut-off of the filter on `d(tau_R - tau_h)/dt`, Hz.
    pub force_derivative_cutoff_hz: f64,
}

impl Default for PffcGains {
    fn default() -> Self {
        Self {
            k1: 1.0,
            k2: 1.0,
            kq: PdGravityGains::default().kp,
            kd: PdGravityGains::default().kd,
            wp: [0.8; 3],
            wi: [0.01; 3],
            wd: [0.002; 3],
            force_derivative_cutoff_hz: 20.0,
        }
    }
}

/// Gravity-compensated PD, eq. (5): `tau = G(q) + K_p e - K_d q'`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct PdGravityGains {
    pub kp: [f64; 3],
    pub kd: [f64; 3],
}

impl Default for PdGravityGains {
    fn default() -> Self {
        Self {
            // The position-gain trial of `rehab-console experiments`: ISE falls with K_q until
            // PFFC with 500 g loses stability near 1200 Nm/rad; half of that (gain margin 2).
            // The ankle gets half the trial's scaling: over the serial link (1-2 ms more
            // delay) the foot's loop rang at 55 Hz with 40 Nm/rad (tests/hardware_emulated.rs).
            kp: [600.0, 240.0, 20.0],
            kd: [2.0, 0.66, 0.06],
        }
    }
}

/// Pure PID on the joint error: `tau = K_p e + K_i int e + K_d e'`. For the comparison it
/// shares `K_p` and `K_d` with PD+G and PFFC, so the three differ only in structure.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct PidGains {
    pub kp: [f64; 3],
    pub ki: [f64; 3],
    pub kd: [f64; 3],
}

impl Default for PidGains {
    fn default() -> Self {
        Self {
            kp: PdGravityGains::default().kp,
            // Integral time 1 s: K_i = K_p / (1 s).
            ki: [600.0, 240.0, 20.0],
            kd: PdGravityGains::default().kd,
        }
    }
}

/// Which controller to run, with its gains.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum Limb3ControllerConfig {
    Pffc(PffcGains),
    Pid(PidGains),
    PdGravity(PdGravityGains),
}

impl Limb3ControllerConfig {
    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            "pffc" => Some(Self::Pffc(PffcGains::default())),
            "pid" => Some(Self::Pid(PidGains::default())),
            "pdg" => Some(Self::PdGravity(PdGravityGains::default())),
            _ => None,
        }
    }

    pub fn name(&self) -> &'static str {
        match self {
            Self::Pffc(_) => "pffc",
            Self::Pid(_) => "pid",
            Self::PdGravity(_) => "pdg",
        }
    }
}

/// A controller with its state (integrators, filters) and its nominal model.
#[derive(Clone, Debug)]
pub struct Limb3Controller {
    config: Limb3ControllerConfig,
    model: Limb3,
    limits: DriveLimits,
    integral: [f64; 3],
    force_error_rate: FilteredDerivative<3>,
}

impl Limb3Controller {
    pub fn new(config: Limb3ControllerConfig, model: Limb3, limits: DriveLimits) -> Self {
        let cutoff = match config {
            Limb3ControllerConfig::Pffc(g) => g.force_derivative_cutoff_hz,
            _ => 20.0,
        };
        Self {
            config,
            model,
            limits,
            integral: [0.0; 3],
            force_error_rate: FilteredDerivative::new(cutoff),
        }
    }

    pub fn config(&self) -> &Limb3ControllerConfig {
        &self.config
    }

    /// Clears integrators and filters, e.g. when a new run starts.
    pub fn reset(&mut self) {
        self.integral = [0.0; 3];
        self.force_error_rate = FilteredDerivative::new(match self.config {
            Limb3ControllerConfig::Pffc(g) => g.force_derivative_cutoff_hz,
            _ => 20.0,
        });
    }

    pub fn step(&mut self, input: &Limb3ControlInput) -> Limb3ControlOutput {
        let e: [f64; 3] = std::array::from_fn(|j| input.setpoint.q[j] - input.q[j]);
        match self.config {
            Limb3ControllerConfig::Pffc(g) => self.pffc(&g, input, &e),
            Limb3ControllerConfig::Pid(g) => self.pid(&g, input, &e),
            Limb3ControllerConfig::PdGravity(g) => {
                let gravity = self.gravity(input);
                let tau =
                    std::array::from_fn(|j| gravity[j] + g.kp[j] * e[j] - g.kd[j] * input.qd[j]);
                self.finish(tau, tau, [0.0; 3], gravity)
            }
        }
    }

    fn gravity(&self, input: &Limb3ControlInput) -> [f64; 3] {
        self.model.gravity(&Vector3::from(input.q)).into()
    }

    /// Eqs. (10), (11), (14).
    fn pffc(
        &mut self,
        g: &PffcGains,
        input: &Limb3ControlInput,
        e: &[f64; 3],
    ) -> Limb3ControlOutput {
        let gravity = self.gravity(input);
        let force_error: [f64; 3] = std::array::from_fn(|j| input.tau_ref[j] - input.tau_h[j]);
        let force_error_rate = self.force_error_rate.update(force_error, input.dt);
        let mut position = [0.0; 3];
        let mut force = [0.0; 3];
        let mut total = [0.0; 3];
        for j in 0..3 {
            let u_p = gravity[j] + g.kq[j] * e[j] - g.kd[j] * input.qd[j];
            let u_f = g.wp[j] * force_error[j]
                + g.wi[j] * self.integral[j]
                + g.wd[j] * force_error_rate[j];
            position[j] = g.k1 * u_p;
            force[j] = g.k2 * u_f;
            total[j] = position[j] + force[j];
        }
        self.integrate(&force_error, &total, &g.wi.map(|w| w * g.k2), input.dt);
        let gravity_part = gravity.map(|x| g.k1 * x);
        self.finish(total, position, force, gravity_part)
    }

    fn pid(&mut self, g: &PidGains, input: &Limb3ControlInput, e: &[f64; 3]) -> Limb3ControlOutput {
        let mut tau = [0.0; 3];
        for j in 0..3 {
            let e_rate = input.setpoint.qd[j] - input.qd[j];
            tau[j] = g.kp[j] * e[j] + g.ki[j] * self.integral[j] + g.kd[j] * e_rate;
        }
        self.integrate(e, &tau, &g.ki, input.dt);
        self.finish(tau, tau, [0.0; 3], [0.0; 3])
    }

    /// Conditional integration with the integral's contribution bounded by the drive limit.
    fn integrate(&mut self, input: &[f64; 3], output: &[f64; 3], gain: &[f64; 3], dt: f64) {
        for j in 0..3 {
            let lim = self.limits.torque_nm[j];
            let pushing_further = output[j].abs() >= lim && input[j] * output[j] > 0.0;
            if !pushing_further && input[j].is_finite() {
                self.integral[j] += input[j] * dt;
            }
            if gain[j] > 0.0 {
                let bound = lim / gain[j];
                self.integral[j] = self.integral[j].clamp(-bound, bound);
            }
        }
    }

    fn finish(
        &self,
        tau: [f64; 3],
        tau_position: [f64; 3],
        tau_force: [f64; 3],
        tau_gravity: [f64; 3],
    ) -> Limb3ControlOutput {
        let (tau, saturated) = self.limits.clamp(tau);
        Limb3ControlOutput {
            tau,
            tau_position,
            tau_force,
            tau_gravity,
            saturated,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::limb3::Limb3Params;
    use proptest::prelude::*;

    fn model() -> Limb3 {
        Limb3::new(Limb3Params::default())
    }

    #[test]
    fn pd_gravity_at_the_setpoint_at_rest_is_pure_gravity() {
        let m = model();
        let mut c = Limb3Controller::new(
            Limb3ControllerConfig::PdGravity(PdGravityGains::default()),
            m,
            DriveLimits::default(),
        );
        let q = [0.3, -0.5, 0.2];
        let out = c.step(&Limb3ControlInput {
            setpoint: JointSetpoint {
                q,
                ..Default::default()
            },
            q,
            dt: 1e-3,
            ..Default::default()
        });
        let g = m.gravity(&Vector3::from(q));
        for j in 0..3 {
            assert!((out.tau[j] - g[j]).abs() < 1e-12);
        }
    }

    #[test]
    fn pffc_without_force_error_equals_pd_gravity() {
        let m = model();
        let mut pffc = Limb3Controller::new(
            Limb3ControllerConfig::Pffc(PffcGains::default()),
            m,
            DriveLimits::default(),
        );
        let mut pdg = Limb3Controller::new(
            Limb3ControllerConfig::PdGravity(PdGravityGains::default()),
            m,
            DriveLimits::default(),
        );
        let input = Limb3ControlInput {
            setpoint: JointSetpoint {
                q: [0.1, 0.0, -0.05],
                ..Default::default()
            },
            q: [0.08, 0.01, -0.04],
            qd: [0.2, -0.1, 0.05],
            tau_h: [0.4, 0.1, 0.0],
            tau_ref: [0.4, 0.1, 0.0],
            dt: 1e-3,
        };
        let a = pffc.step(&input);
        let b = pdg.step(&input);
        assert_eq!(a.tau, b.tau);
        assert_eq!(a.tau_force, [0.0; 3]);
    }

    #[test]
    fn pffc_force_loop_opposes_a_measured_load() {
        // A load measured as -1 Nm at the hip (pulling down) makes the force loop push up
        // with w_p: u_f = w_p (tau_R - tau_h) = 0.8 Nm on the first tick.
        let mut c = Limb3Controller::new(
            Limb3ControllerConfig::Pffc(PffcGains::default()),
            model(),
            DriveLimits::default(),
        );
        let out = c.step(&Limb3ControlInput {
            tau_h: [-1.0, 0.0, 0.0],
            dt: 1e-3,
            ..Default::default()
        });
        assert!((out.tau_force[0] - 0.8).abs() < 0.05, "{:?}", out.tau_force);
    }

    #[test]
    fn pid_integrator_does_not_wind_up_in_saturation() {
        let limits = DriveLimits::default();
        let mut c = Limb3Controller::new(
            Limb3ControllerConfig::Pid(PidGains::default()),
            model(),
            limits,
        );
        let far = Limb3ControlInput {
            setpoint: JointSetpoint {
                q: [1.0, 1.0, 1.0],
                ..Default::default()
            },
            dt: 1e-3,
            ..Default::default()
        };
        for _ in 0..10_000 {
            let out = c.step(&far);
            assert!(out.saturated.iter().all(|s| *s));
        }
        // Error reverses: the output must leave the positive limit at once, not after
        // unwinding ten seconds of integral.
        let back = Limb3ControlInput {
            setpoint: JointSetpoint {
                q: [-0.2, -0.2, -0.2],
                ..Default::default()
            },
            ..far
        };
        let out = c.step(&back);
        for j in 0..3 {
            assert!(
                out.tau[j] < limits.torque_nm[j],
                "joint {j}: {}",
                out.tau[j]
            );
        }
    }

    proptest! {
        #[test]
        fn outputs_are_finite_and_within_limits(
            q in prop::array::uniform3(-10.0f64..10.0),
            qd in prop::array::uniform3(-50.0f64..50.0),
            qs in prop::array::uniform3(-10.0f64..10.0),
            tau_h in prop::array::uniform3(-100.0f64..100.0),
            which in 0usize..3,
            steps in 1usize..50,
            poison in any::<bool>(),
        ) {
            let config = [
                Limb3ControllerConfig::Pffc(PffcGains::default()),
                Limb3ControllerConfig::Pid(PidGains::default()),
                Limb3ControllerConfig::PdGravity(PdGravityGains::default()),
            ][which];
            let limits = DriveLimits::default();
            let mut c = Limb3Controller::new(config, model(), limits);
            for k in 0..steps {
                let mut input = Limb3ControlInput {
                    setpoint: JointSetpoint { q: qs, ..Default::default() },
                    q, qd, tau_h, tau_ref: [0.0; 3], dt: 1e-3,
                };
                if poison && k == steps / 2 { input.tau_h[0] = f64::NAN; input.q[1] = f64::INFINITY; }
                let out = c.step(&input);
                for j in 0..3 {
                    prop_assert!(out.tau[j].is_finite());
                    prop_assert!(out.tau[j].abs() <= limits.torque_nm[j]);
                }
            }
        }
    }
}
