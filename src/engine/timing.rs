//! Per-tick timing of the control loop: period, jitter (|period - nominal|), compute time and
//! deadline misses, in histograms allocated once, so recording costs no allocation.

use hdrhistogram::Histogram;
use serde::Serialize;
use std::time::Duration;

/// Values are nanoseconds from 1 us to 10 s at 2 significant digits (1 % resolution): few
/// enough buckets that a summary costs microseconds, so the loop can publish one itself.
const MIN_NS: u64 = 1_000;
const MAX_NS: u64 = 10_000_000_000;

pub struct TickTiming {
    nominal_ns: u64,
    period: Histogram<u64>,
    jitter: Histogram<u64>,
    compute: Histogram<u64>,
    misses: u64,
    ticks: u64,
    last_start: Option<Duration>,
}

/// Percentiles of one histogram, microseconds.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, serde::Deserialize)]
pub struct Percentiles {
    pub p50_us: f64,
    pub p99_us: f64,
    pub p999_us: f64,
    pub max_us: f64,
}

/// What the engine reports about its timing.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, serde::Deserialize)]
pub struct TimingSummary {
    pub ticks: u64,
    pub deadline_misses: u64,
    pub period: Percentiles,
    pub jitter: Percentiles,
    pub compute: Percentiles,
}

#[derive(Debug, thiserror::Error)]
#[error("timing histograms: {0}")]
pub struct TimingError(#[from] hdrhistogram::CreationError);

impl TickTiming {
    pub fn new(nominal: Duration) -> Result<Self, TimingError> {
        let make = || Histogram::<u64>::new_with_bounds(MIN_NS, MAX_NS, 2);
        Ok(Self {
            nominal_ns: nominal.as_nanos() as u64,
            period: make()?,
            jitter: make()?,
            compute: make()?,
            misses: 0,
            ticks: 0,
            last_start: None,
        })
    }

    /// Records one tick that started at `start` (when the loop woke) and finished its work
    /// at `end`; the tick missed its deadline if the work overran the nominal period.
    pub fn record(&mut self, start: Duration, end: Duration) {
        if let Some(last) = self.last_start {
            let period = start.saturating_sub(last).as_nanos() as u64;
            self.period.saturating_record(period.max(1));
            self.jitter
                .saturating_record(period.abs_diff(self.nominal_ns).max(1));
        }
        let compute = end.saturating_sub(start).as_nanos() as u64;
        self.compute.saturating_record(compute.max(MIN_NS));
        if compute > self.nominal_ns {
            self.misses += 1;
        }
        self.ticks += 1;
        self.last_start = Some(start);
    }

    pub fn summary(&self) -> TimingSummary {
        let p = |h: &Histogram<u64>| {
            let us = |ns: u64| ns as f64 / 1000.0;
            if h.is_empty() {
                return Percentiles::default();
            }
            Percentiles {
                p50_us: us(h.value_at_quantile(0.5)),
                p99_us: us(h.value_at_quantile(0.99)),
                p999_us: us(h.value_at_quantile(0.999)),
                max_us: us(h.max()),
            }
        };
        TimingSummary {
            ticks: self.ticks,
            deadline_misses: self.misses,
            period: p(&self.period),
            jitter: p(&self.jitter),
            compute: p(&self.compute),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_and_misses_follow_the_recorded_ticks() {
        let nominal = Duration::from_millis(1);
        let mut t = TickTiming::new(nominal).unwrap();
        let mut start = Duration::ZERO;
        for k in 0..1000u64 {
            // Every 100th tick wakes 300 us late and overruns its period.
            let late = if k % 100 == 99 { 300 } else { 0 };
            let s = start + Duration::from_micros(late);
            let work = if late > 0 {
                Duration::from_micros(1200)
            } else {
                Duration::from_micros(100)
            };
            t.record(s, s + work);
            start += nominal;
        }
        let s = t.summary();
        assert_eq!(s.ticks, 1000);
        assert_eq!(s.deadline_misses, 10);
        // 2 significant digits: within 1 %.
        assert!((s.period.p50_us - 1000.0).abs() < 10.0, "{s:?}");
        assert!((s.jitter.max_us - 300.0).abs() < 3.0, "{s:?}");
        assert!((s.compute.p50_us - 100.0).abs() < 1.0, "{s:?}");
        assert!((s.compute.max_us - 1200.0).abs() < 12.0, "{s:?}");
    }
}
