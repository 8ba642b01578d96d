//! Offline closed-loop runs of the BWS unit: the seed's variants 1-3 for either controller.

use serde::{Deserialize, Serialize};

use crate::control::bws::{BwsController, BwsControllerKind, BwsGains};
use crate::control::metrics::{ErrorAccumulator, PeakTracker};
use crate::control::signals::BwsSignals;
use crate::control::trajectory::PassivePattern;
use crate::device::sim::bws::{BwsSim, BwsSimConfig};
use crate::model::bws::{BwsParams, BwsState};

/// Control rate the seed's gains need (models.md: stable from 20 kHz up).
pub const DEFAULT_CONTROL_RATE_HZ: f64 = 20_000.0;

/// A run is called diverged once the chair leaves this band: the unit's travel is a few cm.
const DIVERGED_TRAVEL_M: f64 = 0.5;

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct BwsScenario {
    pub pattern: PassivePattern,
    pub support_force_n: f64,
    pub controller: BwsControllerKind,
    pub gains: BwsGains,
    /// The controller's nominal model.
    pub model: BwsParams,
    pub sim: BwsSimConfig,
    pub duration_s: f64,
    pub control_rate_hz: f64,
}

impl BwsScenario {
    /// The seed's variants: 1 = eq. 20 with F = 0, 2 = eq. 20 with F = 300 N,
    /// 3 = eq. 21 with F = 300 N.
    pub fn variant(variant: u8, controller: BwsControllerKind) -> Option<Self> {
        let (pattern, support_force_n) = match variant {
            1 => (PassivePattern::PatientGait, 0.0),
            2 => (PassivePattern::PatientGait, 300.0),
            3 => (PassivePattern::HealthyGait, 300.0),
            _ => return None,
        };
        Some(Self {
            pattern,
            support_force_n,
            controller,
            gains: BwsGains::default(),
            model: BwsParams::default(),
            sim: BwsSimConfig::default(),
            duration_s: 3.0,
            control_rate_hz: DEFAULT_CONTROL_RATE_HZ,
        })
    }
}

/// One logged instant; fields in SI, names as in the CSV header.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct BwsSample {
    pub t: f64,
    pub bws: BwsSignals,
    /// Sliding variables of eq. (3) and `L'` of eq. (18): in `--extended` CSV only.
    pub s_a: f64,
    pub s_p: f64,
    pub lyapunov_rate: f64,
}

impl BwsSample {
    pub const CSV_HEADER: [&'static str; 12] = [
        "t",
        "x_d",
        "x",
        "phi_d",
        "phi",
        "e_p",
        "e_a",
        "m_z",
        "m_z_pd",
        "m_z_comp",
        "support_force",
        "lyapunov",
    ];

    /// Columns `--extended` appends to [`Self::CSV_HEADER`].
    pub const EXTENDED_HEADER: [&'static str; 3] = ["s_a", "s_p", "lyapunov_rate"];

    pub fn extended_record(&self) -> [f64; 3] {
        [self.s_a, self.s_p, self.lyapunov_rate]
    }

    pub fn csv_record(&self) -> [f64; 12] {
        let b = &self.bws;
        [
            self.t,
            b.x_d,
            b.x,
            b.phi_d,
            b.phi,
            b.e_p,
            b.e_a,
            b.m_z,
            b.m_z_pd,
            b.m_z_comp,
            b.support_force,
            b.lyapunov,
        ]
    }
}

/// Summary of a run. Errors after 0.5 s leave out the start-up transient, as the seed's
/// figures do.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct BwsSummary {
    pub controller: BwsControllerKind,
    pub support_force_n: f64,
    pub control_rate_hz: f64,
    pub duration_s: f64,
    pub diverged: bool,
    /// Time at which divergence was detected.
    pub diverged_at_s: Option<f64>,
    pub passive_ise_m2_s: f64,
    pub passive_rms_error_m: f64,
    pub passive_peak_error_m: f64,
    pub passive_peak_error_after_0_5_s_m: f64,
    pub active_rms_error_rad: f64,
    pub active_peak_error_after_0_5_s_rad: f64,
    /// Over the whole run, start-up transient included (the law is ideal: no torque limit).
    pub peak_motor_torque_nm: f64,
    pub peak_motor_torque_after_0_5_s_nm: f64,
    pub rms_pd_torque_after_0_5_s_nm: f64,
    pub rms_compensation_torque_after_0_5_s_nm: f64,
    pub lyapunov_initial: f64,
    pub lyapunov_peak: f64,
    pub lyapunov_peak_after_0_5_s: f64,
    pub lyapunov_final: f64,
    pub support_force_rms_error_n: f64,
}

/// Runs the scenario; `on_sample` receives every `decimation`-th control step.
pub fn run_bws(
    scenario: &BwsScenario,
    decimation: usize,
    mut on_sample: impl FnMut(&BwsSample),
) -> BwsSummary {
    let dt = 1.0 / scenario.control_rate_hz;
    let steps = (scenario.duration_s * scenario.control_rate_hz).round() as u64;
    let mut sim = BwsSim::new(scenario.sim, BwsState::default());
    let mut ctrl = BwsController::new(scenario.controller, scenario.gains, scenario.model);
    let f = scenario.support_force_n;
    let decimation = decimation.max(1) as u64;
    // A countdown, not `k % decimation`: a division per 50 us step shows in the benchmark.
    let mut until_sample = 1;
    let mut setpoints = scenario.pattern.sampler(0.0, dt);

    let mut passive = ErrorAccumulator::<1>::default();
    let mut active = ErrorAccumulator::<1>::default();
    let mut torques = ErrorAccumulator::<2>::default();
    let mut force_error = ErrorAccumulator::<1>::default();
    let mut late_peaks = PeakTracker::<4>::default();
    let mut peak_torque = PeakTracker::<1>::default();
    let mut lyapunov_peak = PeakTracker::<1>::default();
    let mut lyapunov_initial = None;
    let mut lyapunov_final = 0.0;
    let mut diverged_at_s = None;

    for k in 0..steps {
        let t = k as f64 * dt;
        let sensors = sim.sense();
        let measured = sensors.state();
        let sp = setpoints.next_setpoint();
        let out = ctrl.step(&measured, &sp, f, dt);
        sim.step(out.m_z, f, dt);

        let truth = sim.state();
        passive.add([out.e_p], dt);
        active.add([out.e_a], dt);
        force_error.add([sensors.support_force_n - f], dt);
        peak_torque.add([out.m_z]);
        lyapunov_peak.add([out.lyapunov]);
        lyapunov_initial.get_or_insert(out.lyapunov);
        lyapunov_final = out.lyapunov;
        if t >= 0.5 {
            late_peaks.add([out.e_p, out.e_a, out.lyapunov, out.m_z]);
            torques.add([out.m_z_pd, out.m_z_comp], dt);
        }
        until_sample -= 1;
        if until_sample == 0 {
            until_sample = decimation;
            on_sample(&BwsSample {
                t,
                bws: BwsSignals::of_step(&sp, &measured, sensors.support_force_n, &out, out.m_z),
                s_a: out.s_a,
                s_p: out.s_p,
                lyapunov_rate: out.lyapunov_rate,
            });
        }
        if !(truth.x_m.abs() < DIVERGED_TRAVEL_M
            && truth.phi_rad.is_finite()
            && out.m_z.is_finite())
        {
            diverged_at_s = Some(t + dt);
            break;
        }
    }
    let [late_e_p, late_e_a, late_l, late_m_z] = late_peaks.peak();
    let [rms_pd, rms_comp] = torques.rms();
    BwsSummary {
        controller: scenario.controller,
        support_force_n: f,
        control_rate_hz: scenario.control_rate_hz,
        // Counted, not summed: a sum of 60 000 dt drifts in the last digits.
        duration_s: passive.samples() as f64 * dt,
        diverged: diverged_at_s.is_some(),
        diverged_at_s,
        passive_ise_m2_s: passive.ise()[0],
        passive_rms_error_m: passive.rms()[0],
        passive_peak_error_m: passive.peak()[0],
        passive_peak_error_after_0_5_s_m: late_e_p,
        active_rms_error_rad: active.rms()[0],
        active_peak_error_after_0_5_s_rad: late_e_a,
        peak_motor_torque_nm: peak_torque.peak()[0],
        peak_motor_torque_after_0_5_s_nm: late_m_z,
        rms_pd_torque_after_0_5_s_nm: rms_pd,
        rms_compensation_torque_after_0_5_s_nm: rms_comp,
        lyapunov_initial: lyapunov_initial.unwrap_or(0.0),
        lyapunov_peak: lyapunov_peak.peak()[0],
        lyapunov_peak_after_0_5_s: late_l,
        lyapunov_final,
        support_force_rms_error_n: force_error.rms()[0],
    }
}
