//! A servo drive in speed mode, as the BWS unit's hardware has it (the seed: "the signal sent
//! from the computer was proportional to the set rotational speed and the servoinverter
//! controlled the motor torque"): a PI loop on the motor's speed, run by the drive at its own
//! rate, with a torque limit and anti-windup, and the motor's holding brake when disabled.
//! The board emulator and the speed-mode simulated unit share it, so the two differ only by
//! the serial link.

use serde::{Deserialize, Serialize};

use super::bws::BwsSim;

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SpeedServoConfig {
    /// Closed-loop speed bandwidth, rad/s (industrial drives: 600-3000).
    pub bandwidth_rad_per_s: f64,
    /// The drive's peak torque, N m.
    pub torque_limit_nm: f64,
    /// The drive's loop rate, Hz.
    pub loop_rate_hz: f64,
    /// Disabled, the motor's holding brake engages (a BWS unit must not drop its patient):
    /// modelled as the same loop at zero speed, limited to the brake's torque, N m.
    pub brake_torque_nm: f64,
}

impl Default for SpeedServoConfig {
    fn default() -> Self {
        Self {
            bandwidth_rad_per_s: 3000.0,
            torque_limit_nm: 5.0,
            loop_rate_hz: 20_000.0,
            brake_torque_nm: 2.0,
        }
    }
}

/// The drive's state: the integral of the speed error.
#[derive(Clone, Copy, Debug)]
pub struct SpeedServo {
    config: SpeedServoConfig,
    /// `(k_p, k_i)` for the inertia they were tuned to.
    gains: (f64, f64),
    integral_nm: f64,
}

impl SpeedServo {
    /// Tuned for a motor of `inertia_kgm2`: proportional gain for the bandwidth, the integral
    /// corner a quarter of it (the usual choice: little overshoot, no steady error).
    pub fn new(config: SpeedServoConfig, inertia_kgm2: f64) -> Self {
        let k_p = inertia_kgm2 * config.bandwidth_rad_per_s;
        Self {
            config,
            gains: (k_p, k_p * config.bandwidth_rad_per_s / 4.0),
            integral_nm: 0.0,
        }
    }

    pub fn config(&self) -> &SpeedServoConfig {
        &self.config
    }

    /// One loop of the drive: the torque for the speed error, held for `dt`.
    pub fn torque(&mut self, set_speed: f64, measured_speed: f64, dt: f64) -> f64 {
        self.limited_torque(set_speed, measured_speed, dt, self.config.torque_limit_nm)
    }

    fn limited_torque(&mut self, set_speed: f64, measured_speed: f64, dt: f64, limit: f64) -> f64 {
        let (k_p, k_i) = self.gains;
        let error = set_speed - measured_speed;
        let unclamped = k_p * error + self.integral_nm + k_i * error * dt;
        // Anti-windup: the integral only grows while the output is inside the limit.
        if unclamped.abs() < limit {
            self.integral_nm += k_i * error * dt;
        }
        unclamped.clamp(-limit, limit)
    }

    /// Runs the drive against `plant` for `dt` at the drive's own rate; `None` disables it
    /// and the brake holds. Returns the mean torque applied.
    pub fn drive(
        &mut self,
        plant: &mut BwsSim,
        set_speed: Option<f64>,
        support_force_n: f64,
        dt: f64,
    ) -> f64 {
        let steps = (dt * self.config.loop_rate_hz).round().max(1.0);
        let h = dt / steps;
        let mut total = 0.0;
        for _ in 0..steps as u32 {
            let speed = plant.state().phi_rad_per_s;
            let torque = match set_speed {
                Some(w) => self.torque(w, speed, h),
                None => self.limited_torque(0.0, speed, h, self.config.brake_torque_nm),
            };
            plant.step(torque, support_force_n, h);
            total += torque;
        }
        total / steps
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::device::sim::bws::BwsSimConfig;
    use crate::model::bws::{BwsParams, BwsState};

    #[test]
    fn holds_a_set_speed_against_the_spring_without_steady_error() {
        let p = BwsParams::default();
        let mut plant = BwsSim::new(BwsSimConfig::default(), BwsState::default());
        let mut servo = SpeedServo::new(SpeedServoConfig::default(), p.inertia_kgm2);
        // 20 rad/s for 50 ms: the spring winds up and the integral must take its torque.
        for _ in 0..50 {
            servo.drive(&mut plant, Some(20.0), 0.0, 1e-3);
        }
        let speed = plant.state().phi_rad_per_s;
        assert!((speed - 20.0).abs() < 0.05, "{speed}");
    }

    #[test]
    fn answers_a_speed_step_at_its_bandwidth() {
        // A free motor (no chair): the first-order response of a PI loop with the corner at a
        // quarter of the bandwidth reaches 1 - 1/e of the step near 1/bandwidth.
        let p = BwsParams {
            spring_stiffness_n_per_m: 0.0,
            spring_damping: 0.0,
            ..Default::default()
        };
        let config = BwsSimConfig {
            plant: p,
            ..Default::default()
        };
        let mut plant = BwsSim::new(config, BwsState::default());
        let servo_config = SpeedServoConfig::default();
        let mut servo = SpeedServo::new(servo_config, p.inertia_kgm2);
        let tau = 1.0 / servo_config.bandwidth_rad_per_s;
        servo.drive(&mut plant, Some(10.0), 0.0, tau);
        let reached = plant.state().phi_rad_per_s / 10.0;
        assert!(
            (0.6..0.8).contains(&reached),
            "reached {reached} of the step after one time constant"
        );
    }

    #[test]
    fn saturates_at_its_torque_limit_and_does_not_wind_up() {
        let p = BwsParams::default();
        let mut plant = BwsSim::new(BwsSimConfig::default(), BwsState::default());
        let config = SpeedServoConfig {
            torque_limit_nm: 0.01,
            ..Default::default()
        };
        let mut servo = SpeedServo::new(config, p.inertia_kgm2);
        let mean = servo.drive(&mut plant, Some(1000.0), 0.0, 5e-3);
        assert!((mean - 0.01).abs() < 1e-12, "{mean}");
        // Asked to stop, the torque turns round at once: no integral to unwind.
        let t = servo.torque(0.0, plant.state().phi_rad_per_s, 5e-5);
        assert!(t < 0.0, "{t}");
    }

    #[test]
    fn disabled_it_brakes_and_holds_the_patient() {
        // 300 N on the harness with the drive disabled: the brake holds the motor, so the
        // chair only settles into the spring's deflection, 2 F / k_s = 6.2 mm.
        let p = BwsParams::default();
        let mut plant = BwsSim::new(BwsSimConfig::default(), BwsState::default());
        let mut servo = SpeedServo::new(SpeedServoConfig::default(), p.inertia_kgm2);
        for _ in 0..2000 {
            servo.drive(&mut plant, None, 300.0, 1e-3);
        }
        let s = plant.state();
        let expected = 2.0 * 300.0 / p.spring_stiffness_n_per_m;
        assert!(s.phi_rad.abs() < 0.01, "motor turned to {} rad", s.phi_rad);
        assert!(
            (s.x_m - expected).abs() < 0.05 * expected,
            "chair at {} m",
            s.x_m
        );
    }
}
