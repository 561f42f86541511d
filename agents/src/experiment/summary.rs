//! The one percentile convention of every benchmark and report.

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
}
