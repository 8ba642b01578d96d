//! The signals one control tick produces, per device: shared by the offline scenarios and
//! the engine's samples, so a recorder, a plot or a CSV sees the same names everywhere.

use serde::Serialize;

/// One limb tick; per-joint arrays are hip, knee, ankle, SI units.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Limb3Signals {
    pub q_set: [f64; 3],
    pub q: [f64; 3],
    pub e: [f64; 3],
    /// Drive command as applied (after saturation).
    pub tau: [f64; 3],
    /// Position-loop part (`K1 u_p` for PFFC, the whole law for the baselines).
    pub tau_position: [f64; 3],
    /// Force-loop part `K2 u_f`.
    pub tau_force: [f64; 3],
    /// Interaction torque from the load cells.
    pub tau_h: [f64; 3],
    /// Reference interaction torque `tau_R`.
    pub tau_ref: [f64; 3],
}

/// One BWS control step, SI units.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct BwsSignals {
    pub x_d: f64,
    pub x: f64,
    pub phi_d: f64,
    pub phi: f64,
    pub e_p: f64,
    pub e_a: f64,
    pub m_z: f64,
    pub m_z_pd: f64,
    pub m_z_comp: f64,
    pub support_force: f64,
    pub lyapunov: f64,
    /// Set and measured speeds of both parts (the seed's Figs. 5, 18 and 19): `phi_d'` of
    /// eq. (10), `phi'`, `x_d'`, `x'`.
    pub phi_d_dot: f64,
    pub phi_dot: f64,
    pub x_d_dot: f64,
    pub x_dot: f64,
}

impl BwsSignals {
    /// The signals of one step: its set-point, what was measured (`phi`, `x`, rope force),
    /// the law's output, and the torque actually applied.
    pub fn of_step(
        setpoint: &crate::control::trajectory::PassiveSetpoint,
        measured: &crate::model::bws::BwsState,
        support_force_n: f64,
        out: &crate::control::bws::BwsControlOutput,
        applied_torque_nm: f64,
    ) -> Self {
        Self {
            x_d: setpoint.x_m,
            x: measured.x_m,
            phi_d: out.phi_d,
            phi: measured.phi_rad,
            e_p: out.e_p,
            e_a: out.e_a,
            m_z: applied_torque_nm,
            m_z_pd: out.m_z_pd,
            m_z_comp: out.m_z_comp,
            support_force: support_force_n,
            lyapunov: out.lyapunov,
            phi_d_dot: out.phi_d_dot,
            phi_dot: measured.phi_rad_per_s,
            x_d_dot: setpoint.v_m_per_s,
            x_dot: measured.x_m_per_s,
        }
    }
}
