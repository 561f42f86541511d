//! The policy-latency histogram.

use agents::experiment::percentile_index;

/// Latencies in 1 us buckets up to 100 ms (the last bucket holds anything slower): quantiles
/// to 1 us over a soak of any length in fixed memory.
pub struct LatencyHistogram {
    counts: Vec<u64>,
    pub n: u64,
    pub max_ms: f64,
}

impl LatencyHistogram {
    const BUCKETS: usize = 100_000;

    pub fn new() -> Self {
        LatencyHistogram {
            counts: vec![0; Self::BUCKETS],
            n: 0,
            max_ms: 0.0,
        }
    }

    pub fn add(&mut self, ms: f64) {
        let us = (ms * 1e3).max(0.0) as usize;
        self.counts[us.min(Self::BUCKETS - 1)] += 1;
        self.n += 1;
        self.max_ms = self.max_ms.max(ms);
    }

    /// The `q`-quantile by the workspace's one convention
    /// ([`agents::experiment::percentile_index`]): the bucket holding the sample of that
    /// 0-based index, reported as the bucket's upper edge (capped at the maximum), ms. NaN
    /// when empty.
    pub fn quantile(&self, q: f64) -> f64 {
        let Some(index) = percentile_index(self.n as usize, q) else {
            return f64::NAN;
        };
        let mut seen = 0u64;
        for (us, &c) in self.counts.iter().enumerate() {
            seen += c;
            if seen > index as u64 {
                return ((us + 1) as f64 * 1e-3).min(self.max_ms);
            }
        }
        f64::NAN
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_follow_the_one_convention() {
        let mut h = LatencyHistogram::new();
        assert!(h.quantile(0.5).is_nan());
        // 101 samples at 0.5, 1.5, ..., 100.5 us: bucket i holds the sample of index i.
        for i in 0..=100 {
            h.add((i as f64 + 0.5) * 1e-3);
        }
        // The bucket of the sample of index (n - 1) q, reported by its upper edge.
        assert!((h.quantile(0.5) - 0.051).abs() < 1e-12);
        assert!((h.quantile(0.99) - 0.100).abs() < 1e-12);
        assert!((h.quantile(0.0) - 0.001).abs() < 1e-12);
        // The top bucket's edge is capped at the maximum.
        assert!((h.quantile(1.0) - h.max_ms).abs() < 1e-12);
    }
}
