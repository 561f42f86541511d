//! Control-loop period jitter: `|measured period - nominal period|` over a window of the
//! most recent ticks, with its median, 99th percentile and maximum.

use agents::experiment::percentile;
use keyexprs::JitterStats;
use std::collections::VecDeque;
use std::time::Duration;

/// Ticks in the window (68 s at 60 Hz).
pub const WINDOW: usize = 4096;

/// The recent period errors.
#[derive(Debug, Clone)]
pub struct Jitter {
    nominal: Duration,
    errors_us: VecDeque<f64>,
    max_us: f64,
    overruns: u64,
}

impl Jitter {
    /// A window for a loop of nominal period `nominal`.
    pub fn new(nominal: Duration) -> Self {
        Jitter {
            nominal,
            errors_us: VecDeque::with_capacity(WINDOW),
            max_us: 0.0,
            overruns: 0,
        }
    }

    /// Records one measured period.
    pub fn record(&mut self, period: Duration) {
        let err = (period.as_secs_f64() - self.nominal.as_secs_f64()).abs() * 1e6;
        if self.errors_us.len() == WINDOW {
            self.errors_us.pop_front();
        }
        self.errors_us.push_back(err);
        self.max_us = self.max_us.max(err);
    }

    /// Records `n` ticks skipped because the loop fell a whole period behind.
    pub fn overrun(&mut self, n: u64) {
        self.overruns += n;
    }

    /// The statistics of the window (the maximum is since start).
    pub fn stats(&self) -> JitterStats {
        let mut v: Vec<f64> = self.errors_us.iter().copied().collect();
        v.sort_by(f64::total_cmp);
        let pct = |q: f64| percentile(&v, q).unwrap_or(0.0);
        JitterStats {
            period_us: self.nominal.as_secs_f64() * 1e6,
            samples: v.len() as u64,
            p50_us: pct(0.5),
            p99_us: pct(0.99),
            max_us: self.max_us,
            overruns: self.overruns,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_of_known_errors() {
        let mut j = Jitter::new(Duration::from_micros(1000));
        for us in 0..100u64 {
            j.record(Duration::from_micros(1000 + us));
        }
        j.record(Duration::from_micros(500));
        let s = j.stats();
        assert_eq!(s.samples, 101);
        assert_eq!(s.max_us.round(), 500.0);
        assert_eq!(s.p50_us.round(), 50.0);
        assert_eq!(s.p99_us.round(), 99.0);
    }
}
