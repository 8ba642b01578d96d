//! Normal-gait sagittal joint angles for the hip, knee and ankle.
//!
//! Source: the mean curves of healthy adults walking at natural cadence in D. A. Winter,
//! *Biomechanics and Motor Control of Human Movement*, 4th ed., Wiley 2009 (ch. 10 and
//! appendix A), which agree with J. Perry and J. M. Burnfield, *Gait Analysis: Normal and
//! Pathological Function*, 2nd ed., SLACK 2010, ch. 4-6. The table holds those curves at 5 %
//! steps of the gait cycle, rounded to whole degrees: a smooth approximation of the published
//! means (heel strike at 0 %, toe-off near 60 %), not a digitisation of one subject. Peaks:
//! hip 32 deg flexion late in swing and 10 deg extension at 55 %, knee 20 deg in loading
//! response and 62 deg in swing, ankle 11 deg dorsiflexion in late stance and 16 deg
//! plantarflexion at toe-off. A clinic replaces it with a trained trajectory.
//!
//! The curve is the truncated Fourier series of the table (the exact least-squares fit for
//! uniformly spaced samples), so position, velocity and acceleration are smooth and periodic.

use std::f64::consts::PI;

/// Percent of cycle, hip flexion, knee flexion, ankle dorsiflexion, degrees.
pub const NORMAL_GAIT_DEG: [[f64; 4]; 20] = [
    [0.0, 30.0, 5.0, 0.0],
    [5.0, 29.0, 13.0, -5.0],
    [10.0, 26.0, 18.0, -3.0],
    [15.0, 22.0, 20.0, 0.0],
    [20.0, 17.0, 18.0, 3.0],
    [25.0, 12.0, 14.0, 5.0],
    [30.0, 7.0, 10.0, 7.0],
    [35.0, 3.0, 7.0, 8.0],
    [40.0, -1.0, 5.0, 10.0],
    [45.0, -5.0, 5.0, 11.0],
    [50.0, -9.0, 8.0, 10.0],
    [55.0, -10.0, 16.0, 4.0],
    [60.0, -6.0, 30.0, -8.0],
    [65.0, 2.0, 45.0, -16.0],
    [70.0, 12.0, 58.0, -12.0],
    [75.0, 20.0, 62.0, -4.0],
    [80.0, 26.0, 56.0, 0.0],
    [85.0, 30.0, 42.0, 2.0],
    [90.0, 32.0, 25.0, 1.0],
    [95.0, 31.0, 11.0, 0.0],
];

/// Harmonics kept: enough for the knee's swing peak, few enough not to ring between samples.
pub const HARMONICS: usize = 6;

/// A periodic Fourier series `a0 + sum_k a_k cos(k w t) + b_k sin(k w t)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FourierSeries {
    pub mean: f64,
    pub cos: [f64; HARMONICS],
    pub sin: [f64; HARMONICS],
    pub period_s: f64,
}

impl FourierSeries {
    /// Least-squares fit of uniformly spaced samples over one period.
    pub fn fit(samples: &[f64], period_s: f64) -> Self {
        let n = samples.len() as f64;
        let mut cos = [0.0; HARMONICS];
        let mut sin = [0.0; HARMONICS];
        for k in 0..HARMONICS {
            for (i, y) in samples.iter().enumerate() {
                let angle = 2.0 * PI * (k + 1) as f64 * i as f64 / n;
                cos[k] += 2.0 / n * y * angle.cos();
                sin[k] += 2.0 / n * y * angle.sin();
            }
        }
        Self {
            mean: samples.iter().sum::<f64>() / n,
            cos,
            sin,
            period_s,
        }
    }

    /// Value, first and second derivative at `t`.
    pub fn evaluate(&self, t: f64) -> [f64; 3] {
        self.evaluate_harmonics(&harmonics(t, self.period_s))
    }

    /// As [`Self::evaluate`], from harmonics computed once for several series of this period.
    pub fn evaluate_harmonics(&self, h: &Harmonics) -> [f64; 3] {
        let w = 2.0 * PI / self.period_s;
        let mut out = [self.mean, 0.0, 0.0];
        for k in 0..HARMONICS {
            let kw = (k + 1) as f64 * w;
            let (s, c) = h[k];
            out[0] += self.cos[k] * c + self.sin[k] * s;
            out[1] += kw * (-self.cos[k] * s + self.sin[k] * c);
            out[2] += -kw * kw * (self.cos[k] * c + self.sin[k] * s);
        }
        out
    }
}

/// `(sin k w t, cos k w t)` for k = 1..=HARMONICS.
pub type Harmonics = [(f64, f64); HARMONICS];

/// The harmonics by the angle-addition recurrence: one `sin_cos` instead of six.
pub fn harmonics(t: f64, period_s: f64) -> Harmonics {
    let (s1, c1) = (2.0 * PI / period_s * t).sin_cos();
    let mut out = [(s1, c1); HARMONICS];
    for k in 1..HARMONICS {
        let (s, c) = out[k - 1];
        out[k] = (s * c1 + c * s1, c * c1 - s * s1);
    }
    out
}

/// The three joint curves in anatomical convention, radians.
pub fn normal_gait_series(period_s: f64) -> [FourierSeries; 3] {
    let column = |j: usize| -> [f64; 20] {
        let mut out = [0.0; 20];
        for (o, row) in out.iter_mut().zip(NORMAL_GAIT_DEG.iter()) {
            *o = row[j].to_radians();
        }
        out
    };
    [
        FourierSeries::fit(&column(1), period_s),
        FourierSeries::fit(&column(2), period_s),
        FourierSeries::fit(&column(3), period_s),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn series_stays_close_to_the_table() {
        let series = normal_gait_series(1.0);
        for row in NORMAL_GAIT_DEG {
            let t = row[0] / 100.0;
            for j in 0..3 {
                let fitted = series[j].evaluate(t)[0].to_degrees();
                assert!(
                    (fitted - row[j + 1]).abs() < 2.5,
                    "joint {j} at {}%: {fitted} vs {}",
                    row[0],
                    row[j + 1]
                );
            }
        }
    }

    #[test]
    fn derivatives_match_finite_differences() {
        let s = normal_gait_series(4.0)[1];
        let h = 1e-5;
        for k in 0..40 {
            let t = 0.1 * f64::from(k);
            let [_, v, a] = s.evaluate(t);
            let fd_v = (s.evaluate(t + h)[0] - s.evaluate(t - h)[0]) / (2.0 * h);
            let fd_a = (s.evaluate(t + h)[1] - s.evaluate(t - h)[1]) / (2.0 * h);
            assert!((v - fd_v).abs() < 1e-6 && (a - fd_a).abs() < 1e-5);
        }
    }
}
