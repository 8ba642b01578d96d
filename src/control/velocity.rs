//! Discrete differentiation of sampled signals (encoder angles, load-cell torques): a backward
//! difference through a first-order low-pass, the usual choice when only positions are
//! measured and quantisation would make a raw difference useless for a derivative gain.

use std::f64::consts::PI;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FilteredDerivative<const N: usize> {
    previous: Option<[f64; N]>,
    derivative: [f64; N],
    cutoff_hz: f64,
    /// `(dt, alpha)` of the last update: the period rarely changes, `exp` is not free.
    smoothing: (f64, f64),
}

impl<const N: usize> FilteredDerivative<N> {
    pub fn new(cutoff_hz: f64) -> Self {
        Self {
            previous: None,
            derivative: [0.0; N],
            cutoff_hz,
            smoothing: (0.0, 0.0),
        }
    }

    /// Starts from a known rate instead of zero (e.g. the trajectory's initial speed).
    pub fn reset(&mut self, value: [f64; N], derivative: [f64; N]) {
        self.previous = Some(value);
        self.derivative = derivative;
    }

    /// Feeds the sample taken `dt` seconds after the previous one; returns the estimate.
    pub fn update(&mut self, value: [f64; N], dt: f64) -> [f64; N] {
        if let Some(prev) = self.previous {
            if dt > 0.0 {
                if self.smoothing.0 != dt {
                    self.smoothing = (dt, (-2.0 * PI * self.cutoff_hz * dt).exp());
                }
                let alpha = self.smoothing.1;
                for i in 0..N {
                    let raw = (value[i] - prev[i]) / dt;
                    self.derivative[i] = alpha * self.derivative[i] + (1.0 - alpha) * raw;
                }
            }
        }
        self.previous = Some(value);
        self.derivative
    }

    pub fn value(&self) -> [f64; N] {
        self.derivative
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn converges_to_the_slope_of_a_ramp() {
        let mut d = FilteredDerivative::<1>::new(50.0);
        let mut out = [0.0];
        for k in 0..500 {
            out = d.update([3.0 * f64::from(k) * 1e-3], 1e-3);
        }
        assert!((out[0] - 3.0).abs() < 1e-9);
    }

    #[test]
    fn lags_a_sine_like_a_first_order_filter() {
        // Amplitude of the estimate of d/dt sin(w t) is w / sqrt(1 + (w/wc)^2).
        let (w, fc, dt) = (2.0 * PI * 5.0, 50.0, 1e-4);
        let mut d = FilteredDerivative::<1>::new(fc);
        let mut peak: f64 = 0.0;
        for k in 0..40_000 {
            let t = f64::from(k) * dt;
            let v = d.update([(w * t).sin()], dt)[0];
            if t > 2.0 {
                peak = peak.max(v.abs());
            }
        }
        let expected = w / (1.0 + (w / (2.0 * PI * fc)).powi(2)).sqrt();
        assert!(
            (peak - expected).abs() / expected < 0.01,
            "{peak} vs {expected}"
        );
    }
}
