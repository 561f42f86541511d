//! Summary statistics of every benchmark and report: the one percentile convention, and
//! percentile-bootstrap intervals over seeds (Efron & Tibshirani 1993, ch. 13).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The 0-based index of the `q`-quantile among `n` ascending values: the nearest rank to
/// `(n - 1) q`, so `q = 0` is the minimum, `q = 1` the maximum and `q = 0.5` the median (the
/// upper one of an even count's middle pair when `(n - 1) / 2` rounds up). `None` for `n = 0`.
pub fn percentile_index(n: usize, q: f64) -> Option<usize> {
    (n > 0).then(|| ((n - 1) as f64 * q.clamp(0.0, 1.0)).round() as usize)
}

/// The `q`-quantile of ascending `sorted` values by [`percentile_index`]; `None` when empty.
pub fn percentile(sorted: &[f64], q: f64) -> Option<f64> {
    percentile_index(sorted.len(), q).map(|i| sorted[i])
}

/// Resamples of every bootstrap interval: enough that the 2.5% and 97.5% points move by well
/// under a percent of the interval between reruns with different streams.
pub const BOOTSTRAP_RESAMPLES: usize = 4000;

/// Mean of `xs` (`NaN` when empty).
pub fn mean(xs: &[f64]) -> f64 {
    xs.iter().sum::<f64>() / xs.len() as f64
}

/// Median of `xs` by [`percentile`] (`NaN` when empty).
pub fn median(xs: &[f64]) -> f64 {
    let mut v = xs.to_vec();
    v.sort_by(f64::total_cmp);
    percentile(&v, 0.5).unwrap_or(f64::NAN)
}

/// The percentile-bootstrap 95% interval of `statistic` over the `n` seeds: resample seed
/// indices with replacement [`BOOTSTRAP_RESAMPLES`] times (a fixed stream, so reports are
/// reproducible) and take the 2.5% and 97.5% points of the statistic. Paired measures (two
/// learners on the same seeds) resample the same indices for both, which is what a ratio of
/// their means needs. `None` when `n = 0`.
pub fn bootstrap_ci(n: usize, statistic: impl Fn(&[usize]) -> f64) -> Option<(f64, f64)> {
    if n == 0 {
        return None;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(0x5eed_b007);
    let mut idx = vec![0; n];
    let mut stats: Vec<f64> = (0..BOOTSTRAP_RESAMPLES)
        .map(|_| {
            idx.iter_mut().for_each(|i| *i = rng.random_range(0..n));
            statistic(&idx)
        })
        .collect();
    stats.sort_by(f64::total_cmp);
    Some((percentile(&stats, 0.025)?, percentile(&stats, 0.975)?))
}

/// Mean of `xs` over the seed indices `idx` (one bootstrap resample).
pub fn resampled_mean(xs: &[f64], idx: &[usize]) -> f64 {
    idx.iter().map(|&i| xs[i]).sum::<f64>() / idx.len() as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_rank_of_known_values() {
        let v: Vec<f64> = (1..=101).map(f64::from).collect();
        assert_eq!(percentile(&v, 0.5), Some(51.0));
        assert_eq!(percentile(&v, 0.99), Some(100.0));
        assert_eq!(percentile(&v, 0.0), Some(1.0));
        assert_eq!(percentile(&v, 1.0), Some(101.0));
        assert_eq!(percentile(&[], 0.5), None);
        assert_eq!(percentile_index(10, 0.9), Some(8));
    }

    #[test]
    fn bootstrap_interval_covers_the_mean_and_shrinks_with_agreement() {
        let xs: Vec<f64> = (0..20).map(|i| 100.0 + (i % 5) as f64 * 10.0).collect();
        let (lo, hi) = bootstrap_ci(xs.len(), |idx| resampled_mean(&xs, idx)).unwrap();
        let m = mean(&xs);
        assert!(lo < m && m < hi, "{lo} < {m} < {hi}");
        // The standard error is sd / sqrt(n) = 14.1 / 4.47 = 3.2: the interval is about 4 of them.
        assert!(hi - lo > 8.0 && hi - lo < 18.0, "width {}", hi - lo);
        let same = vec![7.0; 20];
        assert_eq!(
            bootstrap_ci(20, |idx| resampled_mean(&same, idx)),
            Some((7.0, 7.0))
        );
        assert_eq!(bootstrap_ci(0, |_| 0.0), None);
        assert_eq!(median(&[3.0, 1.0, 2.0]), 2.0);
    }
}
