//! Natural cubic spline: C2 through the samples, so a recorded table gives continuous velocity
//! and acceleration set-points. Construction allocates; evaluation does not.

use thiserror::Error;

#[derive(Debug, Error, PartialEq)]
pub enum SplineError {
    #[error("a spline needs at least 2 samples, got {0}")]
    TooFewSamples(usize),
    #[error("times and values differ in length ({times} vs {values})")]
    LengthMismatch { times: usize, values: usize },
    #[error("sample {index} is not a finite number")]
    NotFinite { index: usize },
    #[error("time must increase strictly; sample {index} does not")]
    NotMonotone { index: usize },
}

/// Value and first three derivatives of a curve at one instant.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Derivatives {
    pub value: f64,
    pub first: f64,
    pub second: f64,
    pub third: f64,
}

#[derive(Clone, Debug, PartialEq)]
pub struct CubicSpline {
    times: Vec<f64>,
    values: Vec<f64>,
    /// Second derivative at each knot.
    curvature: Vec<f64>,
}

impl CubicSpline {
    /// Natural end conditions (zero second derivative at both ends).
    pub fn natural(times: &[f64], values: &[f64]) -> Result<Self, SplineError> {
        validate(times, values)?;
        let n = times.len();
        let mut curvature = vec![0.0; n];
        if n > 2 {
            // Thomas algorithm on the (n-2) interior equations.
            let m = n - 2;
            let mut diag = vec![0.0; m];
            let mut upper = vec![0.0; m];
            let mut rhs = vec![0.0; m];
            for i in 0..m {
                let h0 = times[i + 1] - times[i];
                let h1 = times[i + 2] - times[i + 1];
                diag[i] = 2.0 * (h0 + h1);
                upper[i] = h1;
                rhs[i] =
                    6.0 * ((values[i + 2] - values[i + 1]) / h1 - (values[i + 1] - values[i]) / h0);
            }
            for i in 1..m {
                let lower = times[i + 1] - times[i];
                let w = lower / diag[i - 1];
                diag[i] -= w * upper[i - 1];
                rhs[i] -= w * rhs[i - 1];
            }
            curvature[m] = rhs[m - 1] / diag[m - 1];
            for i in (0..m - 1).rev() {
                curvature[i + 1] = (rhs[i] - upper[i] * curvature[i + 2]) / diag[i];
            }
        }
        Ok(Self {
            times: times.to_vec(),
            values: values.to_vec(),
            curvature,
        })
    }

    pub fn start(&self) -> f64 {
        self.times[0]
    }

    pub fn end(&self) -> f64 {
        self.times[self.times.len() - 1]
    }

    /// Evaluates at `t`; outside the table the end value is held with zero derivatives, so a
    /// replay that runs past its last sample stands still instead of extrapolating.
    pub fn evaluate(&self, t: f64) -> Derivatives {
        let n = self.times.len();
        if t < self.times[0] || t.is_nan() {
            return Derivatives {
                value: self.values[0],
                ..Default::default()
            };
        }
        if t > self.times[n - 1] {
            return Derivatives {
                value: self.values[n - 1],
                ..Default::default()
            };
        }
        let i = match self.times.binary_search_by(|x| x.total_cmp(&t)) {
            Ok(i) => i.min(n - 2),
            Err(i) => i - 1,
        };
        let (t0, t1) = (self.times[i], self.times[i + 1]);
        let (y0, y1) = (self.values[i], self.values[i + 1]);
        let (m0, m1) = (self.curvature[i], self.curvature[i + 1]);
        let h = t1 - t0;
        let a = (t1 - t) / h;
        let b = (t - t0) / h;
        let value = a * y0 + b * y1 + ((a * a * a - a) * m0 + (b * b * b - b) * m1) * h * h / 6.0;
        let first =
            (y1 - y0) / h - (3.0 * a * a - 1.0) * h * m0 / 6.0 + (3.0 * b * b - 1.0) * h * m1 / 6.0;
        let second = a * m0 + b * m1;
        let third = (m1 - m0) / h;
        Derivatives {
            value,
            first,
            second,
            third,
        }
    }
}

fn validate(times: &[f64], values: &[f64]) -> Result<(), SplineError> {
    if times.len() != values.len() {
        return Err(SplineError::LengthMismatch {
            times: times.len(),
            values: values.len(),
        });
    }
    if times.len() < 2 {
        return Err(SplineError::TooFewSamples(times.len()));
    }
    for (index, (t, v)) in times.iter().zip(values).enumerate() {
        if !t.is_finite() || !v.is_finite() {
            return Err(SplineError::NotFinite { index });
        }
        if index > 0 && *t <= times[index - 1] {
            return Err(SplineError::NotMonotone { index });
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn reproduces_a_straight_line_exactly() {
        // A straight line has zero curvature everywhere: the natural spline is exact.
        let t: Vec<f64> = (0..6).map(f64::from).collect();
        let y: Vec<f64> = t.iter().map(|t| 2.0 * t - 1.0).collect();
        let s = CubicSpline::natural(&t, &y).unwrap();
        for k in 0..50 {
            let tt = 0.1 * f64::from(k);
            let d = s.evaluate(tt);
            assert!((d.value - (2.0 * tt - 1.0)).abs() < 1e-12);
            assert!((d.first - 2.0).abs() < 1e-12);
            assert!(d.second.abs() < 1e-12);
        }
    }

    #[test]
    fn approximates_sine_and_its_derivatives() {
        let t: Vec<f64> = (0..=200).map(|k| f64::from(k) * 0.01).collect();
        let y: Vec<f64> = t.iter().map(|t| (3.0 * t).sin()).collect();
        let s = CubicSpline::natural(&t, &y).unwrap();
        for k in 10..190 {
            let tt = f64::from(k) * 0.01 + 0.005;
            let d = s.evaluate(tt);
            assert!((d.value - (3.0 * tt).sin()).abs() < 1e-6);
            assert!((d.first - 3.0 * (3.0 * tt).cos()).abs() < 1e-3);
            assert!((d.second + 9.0 * (3.0 * tt).sin()).abs() < 2e-2);
        }
    }

    #[test]
    fn rejects_bad_tables() {
        assert_eq!(
            CubicSpline::natural(&[0.0], &[1.0]),
            Err(SplineError::TooFewSamples(1))
        );
        assert_eq!(
            CubicSpline::natural(&[0.0, 1.0, 1.0], &[1.0, 2.0, 3.0]),
            Err(SplineError::NotMonotone { index: 2 })
        );
        assert_eq!(
            CubicSpline::natural(&[0.0, 1.0], &[1.0, f64::NAN]),
            Err(SplineError::NotFinite { index: 1 })
        );
    }

    proptest! {
        /// Through every knot, continuous in value, slope and curvature across knots, and
        /// the hold outside the table.
        #[test]
        fn interpolates_and_is_c2(
            steps in prop::collection::vec(0.01f64..1.0, 2..30),
            values in prop::collection::vec(-3.0f64..3.0, 31),
        ) {
            let mut t = vec![0.0];
            for h in &steps { let last = t[t.len() - 1]; t.push(last + h); }
            let y = &values[..t.len()];
            let s = CubicSpline::natural(&t, y).unwrap();
            for (ti, yi) in t.iter().zip(y) {
                prop_assert!((s.evaluate(*ti).value - yi).abs() < 1e-9);
            }
            for ti in &t[1..t.len() - 1] {
                let eps = 1e-9;
                let l = s.evaluate(ti - eps);
                let r = s.evaluate(ti + eps);
                let scale = 1.0 + l.first.abs() + l.second.abs();
                // Allow what the curve itself moves over 2 eps.
                let slope_move = 4.0 * eps * (l.second.abs() + r.second.abs());
                let curvature_move = 4.0 * eps * (l.third.abs() + r.third.abs());
                prop_assert!((l.value - r.value).abs() < 1e-6 * scale);
                prop_assert!((l.first - r.first).abs() < 1e-6 * scale + slope_move);
                prop_assert!((l.second - r.second).abs() < 1e-6 * scale + curvature_move);
            }
            let after = s.evaluate(t[t.len() - 1] + 1.0);
            prop_assert_eq!(after.value, y[y.len() - 1]);
            prop_assert_eq!(after.first, 0.0);
        }
    }
}
