//! Time for the control loop, injected: a real monotonic clock that sleeps and then spins to
//! its deadline, and a simulated clock that jumps, so tests run the loop tick by tick, faster
//! than real time and deterministically.

use std::time::{Duration, Instant};

pub trait Clock: Send {
    /// Monotonic time since the clock's epoch.
    fn now(&self) -> Duration;
    /// Returns once `now() >= deadline`, with the time it returned at.
    fn wait_until(&mut self, deadline: Duration) -> Duration;
    /// Whether a loop on this clock should ask for real-time scheduling. A simulated clock
    /// never waits, so a loop on it must not hog a core at real-time priority.
    fn wants_realtime_priority(&self) -> bool {
        true
    }
}

/// `Instant`-based. Sleeping is coarse (the kernel wakes us tens of microseconds late), so
/// the clock sleeps until `spin` before the deadline and busy-waits the rest.
pub struct RealClock {
    epoch: Instant,
    spin: Duration,
}

impl RealClock {
    /// Busy-wait margin. Measured with `rehab-console bench engine` on the 2-core VM this
    /// project runs on: with 200 us, wake-ups from an idle core came up to 9 ms late at
    /// p99.9 (the hypervisor parks idle vCPUs) and p99 jitter was 97 us; with 500 us, p99
    /// jitter fell to the histogram's 1 us floor. The price is half a core spent spinning.
    pub const DEFAULT_SPIN: Duration = Duration::from_micros(500);

    pub fn new() -> Self {
        Self::with_spin(Self::DEFAULT_SPIN)
    }

    pub fn with_spin(spin: Duration) -> Self {
        Self {
            epoch: Instant::now(),
            spin,
        }
    }
}

impl Default for RealClock {
    fn default() -> Self {
        Self::new()
    }
}

impl Clock for RealClock {
    fn now(&self) -> Duration {
        self.epoch.elapsed()
    }

    fn wait_until(&mut self, deadline: Duration) -> Duration {
        let now = self.now();
        if deadline > now + self.spin {
            std::thread::sleep(deadline - now - self.spin);
        }
        loop {
            let now = self.now();
            if now >= deadline {
                return now;
            }
            std::hint::spin_loop();
        }
    }
}

/// A clock that only moves when told to: `wait_until` jumps to the deadline, and
/// [`SimClock::spend`] models time spent computing.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SimClock {
    now: Duration,
}

impl SimClock {
    pub fn new() -> Self {
        Self::default()
    }

    /// Lets `d` pass, as a tick's work would.
    pub fn spend(&mut self, d: Duration) {
        self.now += d;
    }
}

impl Clock for SimClock {
    fn now(&self) -> Duration {
        self.now
    }

    fn wait_until(&mut self, deadline: Duration) -> Duration {
        self.now = self.now.max(deadline);
        self.now
    }

    fn wants_realtime_priority(&self) -> bool {
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sim_clock_jumps_to_deadlines_and_never_goes_back() {
        let mut c = SimClock::new();
        assert_eq!(
            c.wait_until(Duration::from_millis(3)),
            Duration::from_millis(3)
        );
        c.spend(Duration::from_millis(5));
        // A deadline already passed returns at once, at the current time.
        assert_eq!(
            c.wait_until(Duration::from_millis(4)),
            Duration::from_millis(8)
        );
    }

    #[test]
    fn real_clock_does_not_return_before_its_deadline() {
        let mut c = RealClock::new();
        for k in 1..=20u64 {
            let deadline = Duration::from_micros(500 * k);
            assert!(c.wait_until(deadline) >= deadline);
        }
    }
}
