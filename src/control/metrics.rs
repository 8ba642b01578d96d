//! Tracking metrics: ISE, RMS and peak error, accumulated one sample at a time.
//!
//! ISE is `integral e^2 dt` (rectangle rule at the sample period). For joint angles its unit
//! is rad^2 s, for the BWS passive part m^2 s; the unit is part of every field name.

use serde::{Deserialize, Serialize};

/// Running statistics of an error signal with `N` channels.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ErrorAccumulator<const N: usize> {
    sum_sq_dt: [f64; N],
    sum_sq: [f64; N],
    peak_abs: [f64; N],
    samples: u64,
    duration_s: f64,
}

impl<const N: usize> Default for ErrorAccumulator<N> {
    fn default() -> Self {
        Self {
            sum_sq_dt: [0.0; N],
            sum_sq: [0.0; N],
            peak_abs: [0.0; N],
            samples: 0,
            duration_s: 0.0,
        }
    }
}

impl<const N: usize> ErrorAccumulator<N> {
    pub fn add(&mut self, error: [f64; N], dt: f64) {
        for i in 0..N {
            let e = error[i];
            self.sum_sq_dt[i] += e * e * dt;
            self.sum_sq[i] += e * e;
            // NaN must not hide: max() would drop it.
            if e.is_nan() || e.abs() > self.peak_abs[i] {
                self.peak_abs[i] = e.abs();
            }
        }
        self.samples += 1;
        self.duration_s += dt;
    }

    pub fn ise(&self) -> [f64; N] {
        self.sum_sq_dt
    }

    pub fn rms(&self) -> [f64; N] {
        let n = self.samples.max(1) as f64;
        self.sum_sq.map(|s| (s / n).sqrt())
    }

    pub fn peak(&self) -> [f64; N] {
        self.peak_abs
    }

    pub fn samples(&self) -> u64 {
        self.samples
    }

    pub fn duration_s(&self) -> f64 {
        self.duration_s
    }
}

/// Running maximum of a non-negative quantity (force magnitude, torque error).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PeakTracker<const N: usize> {
    peak: [f64; N],
}

impl<const N: usize> Default for PeakTracker<N> {
    fn default() -> Self {
        Self { peak: [0.0; N] }
    }
}

impl<const N: usize> PeakTracker<N> {
    pub fn add(&mut self, values: [f64; N]) {
        for i in 0..N {
            let v = values[i].abs();
            if v.is_nan() || v > self.peak[i] {
                self.peak[i] = v;
            }
        }
    }

    pub fn peak(&self) -> [f64; N] {
        self.peak
    }
}

/// Per-joint tracking summary of one limb run.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct Limb3Metrics {
    pub duration_s: f64,
    pub ise_rad2_s: [f64; 3],
    pub rms_error_rad: [f64; 3],
    pub peak_error_rad: [f64; 3],
    /// Largest interaction force magnitude at any cuff.
    pub peak_interaction_force_n: f64,
    /// Largest |joint torque - reference joint torque|, if a reference was given.
    pub peak_torque_error_nm: Option<[f64; 3]>,
    /// Largest drive command.
    pub peak_torque_nm: [f64; 3],
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ise_rms_peak_of_a_sine_match_their_closed_forms() {
        // e(t) = A sin(2 pi t) over 3 s: ISE = A^2 * 3 / 2, RMS = A / sqrt 2, peak = A.
        let (a, dt) = (0.02, 1e-4);
        let mut acc = ErrorAccumulator::<1>::default();
        for k in 0..30_000 {
            let t = f64::from(k) * dt;
            acc.add([a * (2.0 * std::f64::consts::PI * t).sin()], dt);
        }
        assert!((acc.ise()[0] - a * a * 1.5).abs() < 1e-9);
        assert!((acc.rms()[0] - a / 2f64.sqrt()).abs() < 1e-9);
        assert!((acc.peak()[0] - a).abs() < 1e-8);
        assert!((acc.duration_s() - 3.0).abs() < 1e-9);
    }

    #[test]
    fn nan_is_reported_not_hidden() {
        let mut acc = ErrorAccumulator::<1>::default();
        acc.add([0.1], 1e-3);
        acc.add([f64::NAN], 1e-3);
        acc.add([0.2], 1e-3);
        assert!(acc.peak()[0].is_nan());
        let mut p = PeakTracker::<1>::default();
        p.add([f64::NAN]);
        p.add([1.0]);
        assert!(p.peak()[0].is_nan());
    }
}
