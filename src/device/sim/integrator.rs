//! Classic fourth-order Runge-Kutta on a fixed-size state.
//!
//! Why RK4: both plants are smooth between control updates (the drive torque is held over a
//! sub-step, the friction is regularised), so an explicit fixed-step method of high order is
//! accurate at steps far below the plants' time constants, deterministic, and allocation-free.
//! Its stability interval on the negative real axis (|lambda h| < 2.78) covers the stiffest
//! term, the friction slope at rest, at the sub-steps used (see each simulator). Variable-step
//! or implicit solvers would buy nothing here and cost determinism of the step count.

/// One RK4 step of `y' = f(t, y)` from `t` over `h`.
pub fn rk4_step<const N: usize>(
    t: f64,
    y: &[f64; N],
    h: f64,
    mut f: impl FnMut(f64, &[f64; N]) -> [f64; N],
) -> [f64; N] {
    let axpy = |a: &[f64; N], s: f64, b: &[f64; N]| -> [f64; N] {
        std::array::from_fn(|i| a[i] + s * b[i])
    };
    let k1 = f(t, y);
    let k2 = f(t + 0.5 * h, &axpy(y, 0.5 * h, &k1));
    let k3 = f(t + 0.5 * h, &axpy(y, 0.5 * h, &k2));
    let k4 = f(t + h, &axpy(y, h, &k3));
    std::array::from_fn(|i| y[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn harmonic_oscillator_error_is_fourth_order() {
        // y'' = -y from (1, 0): exact cos t. Halving h must cut the error about 16 times.
        let run = |h: f64| {
            let mut y = [1.0, 0.0];
            let n = (2.0 / h).round() as usize;
            for k in 0..n {
                y = rk4_step(k as f64 * h, &y, h, |_, y| [y[1], -y[0]]);
            }
            (y[0] - 2f64.cos()).abs()
        };
        let ratio = run(0.02) / run(0.01);
        assert!((ratio - 16.0).abs() < 1.0, "{ratio}");
    }
}
