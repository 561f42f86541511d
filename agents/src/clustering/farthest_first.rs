//! Farthest-first choice of initial cluster centres among states, from their counts. SC-Rmax
//! seeds its EM restarts with it ([`crate::learners::ScRmax::restart`]) and the CRP clustering
//! seeds its split proposals with it ([`crate::clustering::CrpClustering`]).

use crate::model::CountTable;
use crate::model::Moments;
use rand::Rng;

/// The law of `(s, a)` smoothed by a pseudo-count `alpha` per outcome: `(n_sao + alpha) / (n_sa + H alpha)`.
pub fn smoothed_law(counts: &CountTable, s: usize, a: usize, alpha: f64) -> Vec<f64> {
    let row = counts.row(s, a);
    let z: f64 = row.iter().sum::<f64>() + alpha * row.len() as f64;
    row.iter().map(|c| (c + alpha) / z).collect()
}

/// The total count of state `s`.
pub fn state_total(counts: &CountTable, s: usize) -> f64 {
    let per_state = counts.spec().n_actions * counts.spec().n_outcomes;
    counts.as_slice()[s * per_state..(s + 1) * per_state]
        .iter()
        .sum()
}

/// Distance of two states: the mean L1 distance of their smoothed laws over the actions both
/// have data for (0 when they share none).
pub fn law_distance(counts: &CountTable, s: usize, t: usize, alpha: f64) -> f64 {
    let na = counts.spec().n_actions;
    let shared: Vec<usize> = (0..na)
        .filter(|&a| counts.visits(s, a) > 0.0 && counts.visits(t, a) > 0.0)
        .collect();
    if shared.is_empty() {
        return 0.0;
    }
    let total: f64 = shared
        .iter()
        .map(|&a| {
            smoothed_law(counts, s, a, alpha)
                .iter()
                .zip(smoothed_law(counts, t, a, alpha))
                .map(|(p, q)| (p - q).abs())
                .sum::<f64>()
        })
        .sum();
    total / shared.len() as f64
}

/// The squared distance of two relocation means in units of `scale` (per component):
/// `sum_i ((mean_a - mean_b)_i / scale_i)^2`; `None` unless both have weight.
pub fn mean_gap(a: &Moments, b: &Moments, scale: &[f64; 3]) -> Option<f64> {
    let (a, b) = (a.mean()?, b.mean()?);
    Some((0..3).map(|i| ((a[i] - b[i]) / scale[i]).powi(2)).sum())
}

/// Distance of two states on their relocations: the mean [`mean_gap`] over the actions both
/// have relocations for (0 when they share none).
pub fn relocation_distance(counts: &CountTable, s: usize, t: usize, scale: &[f64; 3]) -> f64 {
    let m = counts.moments();
    let gaps: Vec<f64> = (0..counts.spec().n_actions)
        .filter_map(|a| mean_gap(m.get(s, a), m.get(t, a), scale))
        .collect();
    if gaps.is_empty() {
        0.0
    } else {
        gaps.iter().sum::<f64>() / gaps.len() as f64
    }
}

/// `k` centres among `candidates`: the first is the candidate with the most data, each next
/// one the candidate farthest ([`law_distance`]) from every centre chosen so far. `None` with
/// fewer than `k` candidates. Deterministic: ties go to the earliest candidate.
pub fn farthest_first(
    counts: &CountTable,
    candidates: &[usize],
    k: usize,
    alpha: f64,
) -> Option<Vec<usize>> {
    farthest_first_by(
        candidates,
        k,
        |s| state_total(counts, s),
        |s, t| law_distance(counts, s, t, alpha),
    )
}

/// [`farthest_first`] over any items, with `size` the amount of data of an item and
/// `distance` the dissimilarity of two.
pub fn farthest_first_by(
    candidates: &[usize],
    k: usize,
    size: impl Fn(usize) -> f64,
    distance: impl Fn(usize, usize) -> f64,
) -> Option<Vec<usize>> {
    if candidates.len() < k || candidates.is_empty() {
        return None;
    }
    let first =
        candidates
            .iter()
            .copied()
            .fold(candidates[0], |b, s| if size(s) > size(b) { s } else { b });
    let mut centres = vec![first];
    let mut nearest: Vec<f64> = candidates.iter().map(|&s| distance(s, first)).collect();
    while centres.len() < k {
        let (i, _) = nearest
            .iter()
            .enumerate()
            .fold(
                (0, f64::NEG_INFINITY),
                |b, (i, &d)| if d > b.1 { (i, d) } else { b },
            );
        let c = candidates[i];
        centres.push(c);
        for (d, &s) in nearest.iter_mut().zip(candidates) {
            *d = d.min(distance(s, c));
        }
    }
    Some(centres)
}

/// `k` centres among `candidates` drawn the k-means++ way: the first uniformly, each next
/// one with probability proportional to its `distance` to the nearest centre chosen so far
/// (an outlier is likely but not certain to be picked, unlike [`farthest_first_by`]). `None`
/// with fewer than `k` candidates.
pub fn seeded_centres_by(
    candidates: &[usize],
    k: usize,
    distance: impl Fn(usize, usize) -> f64,
    rng: &mut impl Rng,
) -> Option<Vec<usize>> {
    if candidates.len() < k || candidates.is_empty() {
        return None;
    }
    let first = candidates[rng.random_range(0..candidates.len())];
    let mut centres = vec![first];
    let mut nearest: Vec<f64> = candidates.iter().map(|&s| distance(s, first)).collect();
    while centres.len() < k {
        let total: f64 = nearest.iter().sum();
        let i = if total > 0.0 {
            let mut u = rng.random::<f64>() * total;
            nearest
                .iter()
                .position(|&d| {
                    u -= d;
                    u < 0.0
                })
                .unwrap_or(nearest.len() - 1)
        } else {
            rng.random_range(0..candidates.len())
        };
        let c = candidates[i];
        centres.push(c);
        for (d, &s) in nearest.iter_mut().zip(candidates) {
            *d = d.min(distance(s, c));
        }
    }
    Some(centres)
}
