//! Series-elastic body-weight-support unit of `bws_sea_gembalczyk2021.txt`, eq. (1):
//!
//! ```text
//! I_Z phi'' + (b_Z + b_s c^2) phi' - b_s c x' + k_s c^2 phi - k_s c x = M_Z
//! m_Z x''   +  b_s x'   - b_s c phi'  + k_s x   - k_s c phi         = 2 F
//! ```
//!
//! with `c = h / (2 pi)`, motor angle `phi` (active part), chair position `x` (passive part),
//! motor torque `M_Z` and set support load `F`. Table 1 gives `m_Z = 10.5 + 2F/g`.

use nalgebra::{Matrix4, Vector4};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

use super::STANDARD_GRAVITY;

/// Table 1 of the seed. `h` is 5 mm: the table's unit column says mm next to 0.005, and only
/// 0.005 m makes the model consistent (models.md).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct BwsParams {
    /// Reduced moment of inertia of the active part `I_Z`, kg m^2.
    pub inertia_kgm2: f64,
    /// Constant part of the reduced passive mass, `m_Z = base + 2F/g`, kg.
    pub passive_mass_base_kg: f64,
    /// Motion resistance of the active part `b_Z`, kg m^2/s.
    pub motor_damping: f64,
    /// Damping of the series elastic element `b_s`, kg/s.
    pub spring_damping: f64,
    /// Stiffness of the series elastic element `k_s`, N/m.
    pub spring_stiffness_n_per_m: f64,
    /// Ball-screw lead `h`, m.
    pub screw_lead_m: f64,
    pub gravity_mps2: f64,
}

impl Default for BwsParams {
    fn default() -> Self {
        Self {
            inertia_kgm2: 0.00018,
            passive_mass_base_kg: 10.5,
            motor_damping: 0.0005,
            spring_damping: 300.0,
            spring_stiffness_n_per_m: 96_800.0,
            screw_lead_m: 0.005,
            gravity_mps2: STANDARD_GRAVITY,
        }
    }
}

/// Generalised coordinates and speeds of eq. (1).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct BwsState {
    pub phi_rad: f64,
    pub phi_rad_per_s: f64,
    pub x_m: f64,
    pub x_m_per_s: f64,
}

impl BwsState {
    pub fn to_vector(self) -> Vector4<f64> {
        Vector4::new(self.phi_rad, self.phi_rad_per_s, self.x_m, self.x_m_per_s)
    }

    pub fn from_vector(v: &Vector4<f64>) -> Self {
        Self {
            phi_rad: v[0],
            phi_rad_per_s: v[1],
            x_m: v[2],
            x_m_per_s: v[3],
        }
    }
}

impl BwsParams {
    /// `c = h / (2 pi)`, metres of screw travel per radian of motor.
    pub fn screw_ratio(&self) -> f64 {
        self.screw_lead_m / (2.0 * PI)
    }

    /// Table 1: `m_Z = 10.5 + 2F/g`, the patient's mass taken up in proportion to the support.
    pub fn passive_mass_kg(&self, support_force_n: f64) -> f64 {
        self.passive_mass_base_kg + 2.0 * support_force_n / self.gravity_mps2
    }

    /// Motor angle that holds support `F` with the chair at `x = 0` and everything at rest:
    /// `phi = -2F / (k_s c)`.
    pub fn static_motor_angle(&self, support_force_n: f64) -> f64 {
        -2.0 * support_force_n / (self.spring_stiffness_n_per_m * self.screw_ratio())
    }

    /// Motor torque that holds that equilibrium: `M_Z = -2 F c`.
    pub fn static_motor_torque(&self, support_force_n: f64) -> f64 {
        -2.0 * support_force_n * self.screw_ratio()
    }

    /// Both accelerations of eq. (1) for a motor torque `M_Z` and support `F`.
    pub fn accelerations(
        &self,
        s: &BwsState,
        motor_torque_nm: f64,
        support_force_n: f64,
    ) -> (f64, f64) {
        let c = self.screw_ratio();
        let (bs, ks) = (self.spring_damping, self.spring_stiffness_n_per_m);
        let phi_dd = (motor_torque_nm - (self.motor_damping + bs * c * c) * s.phi_rad_per_s
            + bs * c * s.x_m_per_s
            - ks * c * c * s.phi_rad
            + ks * c * s.x_m)
            / self.inertia_kgm2;
        (phi_dd, self.passive_acceleration(s, support_force_n))
    }

    /// `x''` from the second row of eq. (1): it depends on the state only, which is what lets
    /// the controller differentiate eq. (10) in closed form.
    pub fn passive_acceleration(&self, s: &BwsState, support_force_n: f64) -> f64 {
        let c = self.screw_ratio();
        let (bs, ks) = (self.spring_damping, self.spring_stiffness_n_per_m);
        (2.0 * support_force_n - bs * s.x_m_per_s + bs * c * s.phi_rad_per_s - ks * s.x_m
            + ks * c * s.phi_rad)
            / self.passive_mass_kg(support_force_n)
    }

    /// Force in the rope, as the unit's load cell reads it: half the series element's force
    /// (the chair hangs on a pulley, hence the `2F` of eq. 1). Equals `F` at equilibrium.
    pub fn support_force_n(&self, s: &BwsState) -> f64 {
        let c = self.screw_ratio();
        0.5 * (self.spring_stiffness_n_per_m * (s.x_m - c * s.phi_rad)
            + self.spring_damping * (s.x_m_per_s - c * s.phi_rad_per_s))
    }

    /// Eq. (1) as `z' = A z + B M_Z + E` for `z = (phi, phi', x, x')` at fixed `F`; `E` holds
    /// the `2F` term. Used for exact discretisation in tests and analysis.
    pub fn linear_system(
        &self,
        support_force_n: f64,
    ) -> (Matrix4<f64>, Vector4<f64>, Vector4<f64>) {
        let c = self.screw_ratio();
        let (bs, ks) = (self.spring_damping, self.spring_stiffness_n_per_m);
        let iz = self.inertia_kgm2;
        let mz = self.passive_mass_kg(support_force_n);
        #[rustfmt::skip]
        let a = Matrix4::new(
            0.0, 1.0, 0.0, 0.0,
            -ks * c * c / iz, -(self.motor_damping + bs * c * c) / iz, ks * c / iz, bs * c / iz,
            0.0, 0.0, 0.0, 1.0,
            ks * c / mz, bs * c / mz, -ks / mz, -bs / mz,
        );
        let b = Vector4::new(0.0, 1.0 / iz, 0.0, 0.0);
        let e = Vector4::new(0.0, 0.0, 0.0, 2.0 * support_force_n / mz);
        (a, b, e)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn static_equilibrium_is_rest() {
        let p = BwsParams::default();
        for f in [0.0, 100.0, 300.0] {
            let s = BwsState {
                phi_rad: p.static_motor_angle(f),
                ..Default::default()
            };
            let (a_phi, a_x) = p.accelerations(&s, p.static_motor_torque(f), f);
            assert!(a_phi.abs() < 1e-9 && a_x.abs() < 1e-9, "{a_phi} {a_x}");
            assert!((p.support_force_n(&s) - f).abs() < 1e-9);
        }
        // models.md: with F = 300 N the motor sits near -7.79 rad.
        assert!((p.static_motor_angle(300.0) + 7.79).abs() < 0.005);
    }

    #[test]
    fn linear_system_matches_accelerations() {
        let p = BwsParams::default();
        let s = BwsState {
            phi_rad: -1.3,
            phi_rad_per_s: 4.0,
            x_m: 0.004,
            x_m_per_s: -0.02,
        };
        let (a, b, e) = p.linear_system(250.0);
        let zd = a * s.to_vector() + b * 0.2 + e;
        let (phi_dd, x_dd) = p.accelerations(&s, 0.2, 250.0);
        assert!((zd[1] - phi_dd).abs() < 1e-9 * phi_dd.abs().max(1.0));
        assert!((zd[3] - x_dd).abs() < 1e-9 * x_dd.abs().max(1.0));
    }
}
