//! BWS controllers of `bws_sea_gembalczyk2021.txt`: PD plus dynamics compensation (eq. 8,
//! with the active-part set trajectory of eqs. 10-12) and the plain PD baseline the seed
//! compares it with, see `shared/design/models.md`.
//!
//! The plain PD loop is what a standard servo position loop does without a model of the
//! passive part: the motor follows the quasi-static set angle of the series spring,
//! `phi_d = (x_d - 2F/k_s) / c` (eq. 1's static balance), with the same PD law `k_a s_a`
//! and gains, and no compensation term. It therefore ignores the chair's inertia and damping,
//! which is exactly what eq. (10) adds.
//!
//! `phi_d''` is needed inside `v_a'`. It is eq. (10) differentiated in closed form, with `x''`
//! taken from the second row of eq. (1), which depends on the state only:
//! `phi_d'' = (k_p s_p' + m_Z v_p'' + b_s x'' + k_s x' - k_s c phi') / (b_s c)`,
//! so no numerical differentiation is involved.

use serde::{Deserialize, Serialize};

use super::trajectory::PassiveSetpoint;
use crate::model::bws::{BwsParams, BwsState};

/// Table 2 of the seed.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct BwsGains {
    /// `lambda_a`, 1/s.
    pub lambda_a: f64,
    /// `lambda_p`, 1/s.
    pub lambda_p: f64,
    /// `k_a`, kg m^2/s.
    pub k_a: f64,
    /// `k_p`, kg/s.
    pub k_p: f64,
}

impl Default for BwsGains {
    fn default() -> Self {
        Self {
            lambda_a: 120.0,
            lambda_p: 6200.0,
            k_a: 3.0,
            k_p: 120.0,
        }
    }
}

impl BwsGains {
    /// Gains for the speed-mode cascade the hardware runs (the PC's law at 1 kHz, the
    /// drive's speed loop inside it). The seed's hardware ran with "experimentally selected
    /// settings", not Table 2, and Table 2 cannot work there: held over 1 ms as a set speed,
    /// the law does not track at all (it diverges, or errs by more than 2 mm).
    /// Eq. (10) feeds the motor angle back into the set speed at `k_s / b_s` = 323 1/s, a rate
    /// fixed by the plant, so latency limits the loop. These gains track eq. (20) to 0.15 mm
    /// with up to two ticks between reading and drive on a 3000 rad/s drive, and hold the
    /// chair against a load the law does not know with `k_p lambda_p / 2` = 30 N/mm; softer
    /// ones (`lambda_p` 30, `k_p` 120) allow a tick more at a sixteenth of the stiffness
    /// (`tests/bws_speed_mode.rs`).
    pub fn speed_mode() -> Self {
        Self {
            lambda_a: 30.0,
            lambda_p: 60.0,
            k_a: 3.0,
            k_p: 1000.0,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BwsControllerKind {
    /// PD plus compensation, eq. (8): `M_Z = k_a s_a + f_a`.
    PdCompensated,
    /// Plain PD: `M_Z = k_a s_a` toward the quasi-static set angle.
    Pd,
}

impl BwsControllerKind {
    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            "pdc" => Some(Self::PdCompensated),
            "pd" => Some(Self::Pd),
            _ => None,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Self::PdCompensated => "pdc",
            Self::Pd => "pd",
        }
    }
}

/// Every signal the seed plots, for logging.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct BwsControlOutput {
    /// Motor torque command `M_Z`.
    pub m_z: f64,
    /// PD part `k_a s_a`.
    pub m_z_pd: f64,
    /// Compensation part `f_a` (zero for plain PD).
    pub m_z_comp: f64,
    pub phi_d: f64,
    pub phi_d_dot: f64,
    pub phi_d_ddot: f64,
    /// `e_a = phi_d - phi`.
    pub e_a: f64,
    /// `e_p = x_d - x`.
    pub e_p: f64,
    pub s_a: f64,
    pub s_p: f64,
    /// `L = 1/2 I_Z s_a^2 + 1/2 m_Z s_p^2`, eq. (13).
    pub lyapunov: f64,
    /// `L' = -k_a s_a^2 - k_p s_p^2`, eq. (18) (its continuous-time value).
    pub lyapunov_rate: f64,
}

/// The controller with its one state: the integrated set angle `phi_d` (eq. 12).
#[derive(Clone, Copy, Debug)]
pub struct BwsController {
    kind: BwsControllerKind,
    gains: BwsGains,
    /// The controller's nominal model.
    model: BwsParams,
    /// `1 / (b_s c)`, the divisor of eq. (10).
    inv_bs_c: f64,
    /// `(F, m_Z, 1 / m_Z)` for the last support force, so a step does not divide.
    passive_mass: (f64, f64, f64),
    phi_d: f64,
    /// The previous step's `phi_d'`, which eq. (12) integrates over the time since it.
    phi_d_dot: f64,
}

impl BwsController {
    pub fn new(kind: BwsControllerKind, gains: BwsGains, model: BwsParams) -> Self {
        Self {
            kind,
            gains,
            model,
            inv_bs_c: 1.0 / (model.spring_damping * model.screw_ratio()),
            passive_mass: (
                0.0,
                model.passive_mass_kg(0.0),
                1.0 / model.passive_mass_kg(0.0),
            ),
            phi_d: 0.0,
            phi_d_dot: 0.0,
        }
    }

    /// Sets `phi_d` (eq. 12's integration constant), e.g. to the measured angle at start.
    pub fn reset(&mut self, phi_d: f64) {
        self.phi_d = phi_d;
        self.phi_d_dot = 0.0;
    }

    pub fn kind(&self) -> BwsControllerKind {
        self.kind
    }

    /// The set speed for a servo drive in speed mode: `phi_d' + lambda_a e_a`, the motor speed
    /// at which `s_a = e_a' + lambda_a e_a` is zero. The drive's speed loop then does with its
    /// own current loop what `M_Z = k_a s_a + f_a` (eq. 8) does with torque.
    pub fn set_speed(&self, out: &BwsControlOutput) -> f64 {
        out.phi_d_dot + self.gains.lambda_a * out.e_a
    }

    /// One control step, `dt` after the previous one: (PD plus compensation) first brings
    /// `phi_d` up to now with the previous step's `phi_d'` (eq. 12, forward Euler), then
    /// computes `M_Z` from the measured state. At a fixed rate this is the usual update; a
    /// speed-mode board's frames come at uneven intervals, and `phi_d` must move over the
    /// time that actually passed since the last set speed, not the time the last step
    /// expected.
    pub fn step(
        &mut self,
        state: &BwsState,
        setpoint: &PassiveSetpoint,
        support_force_n: f64,
        dt: f64,
    ) -> BwsControlOutput {
        let p = &self.model;
        let g = &self.gains;
        let c = p.screw_ratio();
        let (bs, ks) = (p.spring_damping, p.spring_stiffness_n_per_m);
        if self.passive_mass.0 != support_force_n {
            let m = p.passive_mass_kg(support_force_n);
            self.passive_mass = (support_force_n, m, 1.0 / m);
        }
        let (_, m_z, inv_m_z) = self.passive_mass;
        if self.kind == BwsControllerKind::PdCompensated {
            self.phi_d += self.phi_d_dot * dt;
        }

        let e_p = setpoint.x_m - state.x_m;
        let e_p_dot = setpoint.v_m_per_s - state.x_m_per_s;
        let s_p = e_p_dot + g.lambda_p * e_p;
        let v_p_dot = setpoint.a_m_per_s2 + g.lambda_p * e_p_dot;
        let (phi_d_dot, phi_d_ddot) = match self.kind {
            BwsControllerKind::PdCompensated => {
                // Everything but inertia in eq. (1)'s second row: m_Z x'' = passive_force.
                let passive_force = 2.0 * support_force_n - bs * state.x_m_per_s
                    + bs * c * state.phi_rad_per_s
                    - ks * state.x_m
                    + ks * c * state.phi_rad;
                // Eq. (10)-(11): its numerator is `k_p s_p + m_Z v_p' + b_s c phi' - passive_force`.
                let phi_d_dot = (g.k_p * s_p + m_z * v_p_dot + bs * c * state.phi_rad_per_s
                    - passive_force)
                    * self.inv_bs_c;
                // Eq. (10) differentiated, x'' from eq. (1).
                let x_ddot = passive_force * inv_m_z;
                let e_p_ddot = setpoint.a_m_per_s2 - x_ddot;
                let s_p_dot = e_p_ddot + g.lambda_p * e_p_dot;
                let v_p_ddot = setpoint.jerk_m_per_s3 + g.lambda_p * e_p_ddot;
                let phi_d_ddot =
                    (g.k_p * s_p_dot + m_z * v_p_ddot + bs * x_ddot + ks * state.x_m_per_s
                        - ks * c * state.phi_rad_per_s)
                        * self.inv_bs_c;
                (phi_d_dot, phi_d_ddot)
            }
            BwsControllerKind::Pd => {
                self.phi_d = (setpoint.x_m - 2.0 * support_force_n / ks) / c;
                (setpoint.v_m_per_s / c, setpoint.a_m_per_s2 / c)
            }
        };

        let e_a = self.phi_d - state.phi_rad;
        let e_a_dot = phi_d_dot - state.phi_rad_per_s;
        let s_a = e_a_dot + g.lambda_a * e_a;
        let v_a_dot = phi_d_ddot + g.lambda_a * e_a_dot;
        let f_a = p.inertia_kgm2 * v_a_dot + (p.motor_damping + bs * c * c) * state.phi_rad_per_s
            - bs * c * state.x_m_per_s
            + ks * c * c * state.phi_rad
            - ks * c * state.x_m;
        let m_z_pd = g.k_a * s_a;
        let m_z_comp = match self.kind {
            BwsControllerKind::PdCompensated => f_a,
            BwsControllerKind::Pd => 0.0,
        };
        let out = BwsControlOutput {
            m_z: m_z_pd + m_z_comp,
            m_z_pd,
            m_z_comp,
            phi_d: self.phi_d,
            phi_d_dot,
            phi_d_ddot,
            e_a,
            e_p,
            s_a,
            s_p,
            lyapunov: 0.5 * p.inertia_kgm2 * s_a * s_a + 0.5 * m_z * s_p * s_p,
            lyapunov_rate: -g.k_a * s_a * s_a - g.k_p * s_p * s_p,
        };
        self.phi_d_dot = phi_d_dot;
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn at_equilibrium_with_a_still_chair_the_command_holds_the_load() {
        // Chair at rest at x_d = 0, motor at the static angle: phi_d' = 0 and the
        // compensation torque is exactly the static torque -2 F c.
        let p = BwsParams::default();
        let f = 300.0;
        let state = BwsState {
            phi_rad: p.static_motor_angle(f),
            ..Default::default()
        };
        let mut c = BwsController::new(BwsControllerKind::PdCompensated, BwsGains::default(), p);
        c.reset(state.phi_rad);
        let out = c.step(&state, &PassiveSetpoint::default(), f, 5e-5);
        assert!(out.phi_d_dot.abs() < 1e-9, "{}", out.phi_d_dot);
        assert!(
            (out.m_z - p.static_motor_torque(f)).abs() < 1e-9,
            "{}",
            out.m_z
        );
        assert!(out.lyapunov.abs() < 1e-12);
    }

    proptest! {
        /// Any finite state, set-point and support force gives finite outputs, and L >= 0.
        #[test]
        fn outputs_are_finite_for_finite_inputs(
            phi in -20.0f64..20.0, phi_dot in -500.0f64..500.0,
            x in -0.1f64..0.1, x_dot in -1.0f64..1.0,
            f in 0.0f64..700.0, t in 0.0f64..100.0, pd in any::<bool>(), steps in 1usize..20,
        ) {
            let kind = if pd { BwsControllerKind::Pd } else { BwsControllerKind::PdCompensated };
            let mut c = BwsController::new(kind, BwsGains::default(), BwsParams::default());
            let s = BwsState { phi_rad: phi, phi_rad_per_s: phi_dot, x_m: x, x_m_per_s: x_dot };
            for k in 0..steps {
                let sp = crate::control::trajectory::PassivePattern::HealthyGait.setpoint(t + k as f64 * 5e-5);
                let out = c.step(&s, &sp, f, 5e-5);
                for v in [out.m_z, out.m_z_pd, out.m_z_comp, out.phi_d, out.phi_d_dot, out.phi_d_ddot, out.lyapunov, out.lyapunov_rate] {
                    prop_assert!(v.is_finite());
                }
                prop_assert!(out.lyapunov >= 0.0 && out.lyapunov_rate <= 0.0);
            }
        }

        /// The closed-form phi_d'' equals the time derivative of eq. (10) along the plant's
        /// motion: compare with a central difference of phi_d' over a tiny step of the state.
        #[test]
        fn closed_form_phi_d_ddot_is_the_derivative_of_eq_10(
            phi in -8.0f64..1.0, phi_dot in -20.0f64..20.0,
            x in -0.01f64..0.01, x_dot in -0.1f64..0.1,
            torque in -1.0f64..1.0, f in 0.0f64..400.0, t in 0.0f64..2.0,
        ) {
            let p = BwsParams::default();
            let pattern = crate::control::trajectory::PassivePattern::PatientGait;
            let s0 = BwsState { phi_rad: phi, phi_rad_per_s: phi_dot, x_m: x, x_m_per_s: x_dot };
            let (phi_dd, x_dd) = p.accelerations(&s0, torque, f);
            let h = 1e-7;
            let shifted = |sign: f64| BwsState {
                phi_rad: phi + sign * h * phi_dot,
                phi_rad_per_s: phi_dot + sign * h * phi_dd,
                x_m: x + sign * h * x_dot,
                x_m_per_s: x_dot + sign * h * x_dd,
            };
            let rate = |s: &BwsState, tt: f64| {
                let mut c = BwsController::new(BwsControllerKind::PdCompensated, BwsGains::default(), p);
                c.step(s, &pattern.setpoint(tt), f, 0.0)
            };
            let fd = (rate(&shifted(1.0), t + h).phi_d_dot - rate(&shifted(-1.0), t - h).phi_d_dot) / (2.0 * h);
            let closed = rate(&s0, t).phi_d_ddot;
            prop_assert!((fd - closed).abs() <= 1e-5 * closed.abs().max(1e3), "fd {} closed {}", fd, closed);
        }
    }
}
