//! Joint friction of `limb3_pffc_gam2024.txt` eqs. (15)-(18): static moment `T_m` at rest,
//! Coulomb `F_c sgn(q')` plus viscous `b q'` when moving.
//!
//! The seed's model is discontinuous at `q' = 0` (eq. 18 gives `sgn(0) = 0`, eq. 16 gives `T_m`
//! at rest), which a fixed-step integrator cannot resolve. We use a regularised Stribeck form
//!
//! ```text
//! F(q') = (F_c + (T_m - F_c) exp(-(q'/v_s)^2)) sigma(q'/v_eps) + b q',
//! sigma(u) = u / sqrt(1 + u^2)
//! ```
//!
//! (the algebraic sigmoid has the shape of the usual `tanh` at a fraction of the cost, which
//! matters at up to 17 evaluations per simulated tick),
//!
//! which is 0 at exactly zero speed (eq. 18), rises to about `T_m` within a few `v_eps` of rest
//! (the breakaway of eq. 16), and relaxes to eq. 17 above the Stribeck speed `v_s`. Physically:
//! a joint loaded below `T_m` does not stand perfectly still but creeps at less than about
//! `v_eps`; with the default `v_eps = 0.015 rad/s` a joint held at half its static moment
//! creeps at 0.5 deg/s. The slope at rest, `T_m / v_eps`, is the stiffest term of the plant,
//! and the simulator's sub-step is chosen for it (see `device::sim::limb3`).

use serde::{Deserialize, Serialize};

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct JointFriction {
    /// Static (breakaway) moment `T_m`, Nm.
    pub static_nm: f64,
    /// Coulomb moment `F_c`, Nm.
    pub coulomb_nm: f64,
    /// Viscous coefficient `b`, Nm s/rad.
    pub viscous_nms_per_rad: f64,
    /// Stribeck speed `v_s` over which static relaxes to Coulomb friction, rad/s.
    pub stribeck_rad_per_s: f64,
    /// Regularisation speed `v_eps` of the sign function, rad/s.
    pub regularisation_rad_per_s: f64,
}

impl JointFriction {
    /// Output-side friction of small geared DC motors of the seed's Table 2 (100 W hip,
    /// 50 W knee and ankle): a few percent of the drives' torque, largest at the hip. The seed
    /// gives no values; these are plausible for such gearboxes and small enough for the 50 W
    /// ankle drive to hold its link.
    pub fn seed_defaults() -> [Self; 3] {
        [
            Self::new(0.30, 0.22, 0.08),
            Self::new(0.18, 0.13, 0.05),
            Self::new(0.06, 0.045, 0.015),
        ]
    }

    pub fn new(static_nm: f64, coulomb_nm: f64, viscous_nms_per_rad: f64) -> Self {
        Self {
            static_nm,
            coulomb_nm,
            viscous_nms_per_rad,
            stribeck_rad_per_s: 0.05,
            regularisation_rad_per_s: 0.015,
        }
    }

    pub fn none() -> Self {
        Self::new(0.0, 0.0, 0.0)
    }

    /// Friction torque opposing a joint speed `qd` (rad/s).
    pub fn torque(&self, qd: f64) -> f64 {
        let stribeck = (qd / self.stribeck_rad_per_s).powi(2);
        let level = self.coulomb_nm + (self.static_nm - self.coulomb_nm) * (-stribeck).exp();
        let sign = if self.regularisation_rad_per_s > 0.0 {
            let u = qd / self.regularisation_rad_per_s;
            u / (1.0 + u * u).sqrt()
        } else {
            // eq. (18) exactly, for analysis only: a simulator needs the regularised form.
            qd.signum() * f64::from(u8::from(qd != 0.0))
        };
        level * sign + self.viscous_nms_per_rad * qd
    }

    /// Each scalar scaled by `factor`, for plant/model mismatch.
    pub fn scaled(&self, factor: f64) -> Self {
        Self {
            static_nm: self.static_nm * factor,
            coulomb_nm: self.coulomb_nm * factor,
            viscous_nms_per_rad: self.viscous_nms_per_rad * factor,
            ..*self
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zero_at_rest_and_odd() {
        let f = JointFriction::new(0.3, 0.2, 0.1);
        assert_eq!(f.torque(0.0), 0.0);
        for v in [1e-4, 0.01, 0.3, 2.0] {
            assert!((f.torque(v) + f.torque(-v)).abs() < 1e-15);
        }
    }

    #[test]
    fn breakaway_near_static_then_coulomb_plus_viscous() {
        let f = JointFriction::new(0.3, 0.2, 0.1);
        let near_rest = f.torque(0.04);
        assert!(near_rest > 0.23 && near_rest < 0.3, "{near_rest}");
        // Well above v_s, eq. (17): F_c + b v (within the 1/u^2 tail of the regularisation).
        let v = 2.0;
        assert!(
            (f.torque(v) - (0.2 + 0.1 * v)).abs() < 1e-5,
            "{}",
            f.torque(v)
        );
    }

    #[test]
    fn unregularised_is_eq_18() {
        let mut f = JointFriction::new(0.3, 0.2, 0.1);
        f.regularisation_rad_per_s = 0.0;
        assert_eq!(f.torque(0.0), 0.0);
        assert!((f.torque(2.0) - 0.4).abs() < 1e-12);
        assert!((f.torque(-2.0) + 0.4).abs() < 1e-12);
    }
}
