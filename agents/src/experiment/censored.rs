//! Samples to a threshold over seeds, when some runs never reach it: the censored measure
//! and the paired ratio of two learners, as every learning-curve benchmark reports them.

use crate::experiment::{bootstrap_ci, mean, median, resampled_mean};
use serde_json::{json, Value};

/// Per-seed samples to a threshold with censoring: a run that never settles (`None`) counts
/// as the run's length `steps` and is flagged, so the mean, the median and the interval are
/// lower bounds when any run is censored. Gives the mean with its bootstrap 95% interval,
/// the median, the worst seed over the median, and the per-seed values and flags.
pub fn censored_measure(runs: &[Option<usize>], steps: usize) -> Value {
    let per_seed: Vec<f64> = runs.iter().map(|r| r.unwrap_or(steps) as f64).collect();
    let censored: Vec<bool> = runs.iter().map(Option::is_none).collect();
    let ci = bootstrap_ci(per_seed.len(), |idx| resampled_mean(&per_seed, idx));
    json!({
        "mean": mean(&per_seed),
        "mean_ci95": ci.map(|(lo, hi)| [lo, hi]),
        "median": median(&per_seed),
        "max_over_median": per_seed.iter().cloned().fold(0.0, f64::max) / median(&per_seed),
        "per_seed": per_seed,
        "censored": censored,
        "censored_runs": censored.iter().filter(|&&c| c).count(),
        "mean_is_lower_bound": censored.iter().any(|&c| c),
    })
}

/// `mean(a) / mean(b)` of two [`censored_measure`]s over the same seeds, with the paired bootstrap 95% interval, the ratio
/// of medians and the censoring of both sides: a censored numerator makes the ratio a lower
/// bound, a censored denominator an upper bound, both make it neither.
pub fn paired_ratio(a: &Value, b: &Value) -> Value {
    let seeds = |v: &Value| -> Vec<f64> {
        v["per_seed"]
            .as_array()
            .map(|xs| xs.iter().filter_map(Value::as_f64).collect())
            .unwrap_or_default()
    };
    let (xa, xb) = (seeds(a), seeds(b));
    let n = xa.len().min(xb.len());
    let ci = bootstrap_ci(n, |idx| resampled_mean(&xa, idx) / resampled_mean(&xb, idx));
    let (ca, cb) = (
        a["censored_runs"].as_u64().unwrap_or(0),
        b["censored_runs"].as_u64().unwrap_or(0),
    );
    json!({
        "mean_ratio": mean(&xa) / mean(&xb),
        "mean_ratio_ci95": ci.map(|(lo, hi)| [lo, hi]),
        "median_ratio": median(&xa) / median(&xb),
        "numerator_censored_runs": ca,
        "denominator_censored_runs": cb,
        "bound": match (ca > 0, cb > 0) {
            (false, false) => "exact",
            (true, false) => "lower",
            (false, true) => "upper",
            (true, true) => "unknown",
        },
    })
}
