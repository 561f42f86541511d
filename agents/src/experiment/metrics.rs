//! Evaluation measures: model error against a true law, and agreement of two clusterings.

use crate::learners::Learner;
use crate::model::Ram;

/// Mean over the given states and every action of the L1 distance between the learned and the
/// true next-state law: `mean_{s,a} sum_{s'} |P_hat(s' | s, a) - P(s' | s, a)|`, where both
/// laws are pushed through `eta` (outcomes that land on the same state are merged).
pub fn mean_l1_error(
    learner: &dyn Learner,
    ram: &Ram,
    true_probs: &[f64],
    states: &[usize],
) -> f64 {
    let spec = *ram.spec();
    let (na, h) = (spec.n_actions, spec.n_outcomes);
    let mut p_hat = vec![0.0; h];
    let mut total = 0.0;
    for &s in states {
        for a in 0..na {
            learner.outcome_probs(s, a, &mut p_hat);
            let p = &true_probs[spec.sao(s, a, 0)..spec.sao(s, a, 0) + h];
            total += next_state_l1(ram, s, &p_hat, p);
        }
    }
    if states.is_empty() {
        0.0
    } else {
        total / (states.len() * na) as f64
    }
}

/// `sum_{s'} |P(s') - Q(s')|` of two outcome laws of state `s`, merged through `eta`.
pub fn next_state_l1(ram: &Ram, s: usize, p: &[f64], q: &[f64]) -> f64 {
    let h = p.len();
    let mut err = 0.0;
    for o in 0..h {
        let t = ram.eta_unchecked(s, o);
        // Count each distinct target once, at its first outcome.
        if (0..o).any(|j| ram.eta_unchecked(s, j) == t) {
            continue;
        }
        let diff: f64 = (o..h)
            .filter(|&j| ram.eta_unchecked(s, j) == t)
            .map(|j| p[j] - q[j])
            .sum();
        err += diff.abs();
    }
    err
}

/// The adjusted Rand index (Hubert & Arabie 1985) of two labelings of the same items:
/// `(RI - E[RI]) / (max RI - E[RI])` over the contingency table; 1 for identical partitions
/// (up to relabelling), about 0 for independent ones. Two single-cluster labelings give 1.
pub fn adjusted_rand_index(a: &[u32], b: &[u32]) -> f64 {
    let n = a.len().min(b.len());
    if n < 2 {
        return 1.0;
    }
    let ka = a.iter().max().map_or(0, |&k| k as usize + 1);
    let kb = b.iter().max().map_or(0, |&k| k as usize + 1);
    let mut table = vec![0u64; ka * kb];
    for i in 0..n {
        table[a[i] as usize * kb + b[i] as usize] += 1;
    }
    let pairs = |x: u64| (x * x.saturating_sub(1)) as f64 / 2.0;
    let index: f64 = table.iter().map(|&x| pairs(x)).sum();
    let rows: f64 = table.chunks(kb).map(|r| pairs(r.iter().sum())).sum();
    let cols: f64 = (0..kb)
        .map(|j| pairs((0..ka).map(|i| table[i * kb + j]).sum()))
        .sum();
    let total = pairs(n as u64);
    let expected = rows * cols / total;
    let max = (rows + cols) / 2.0;
    if (max - expected).abs() < 1e-12 {
        1.0
    } else {
        (index - expected) / (max - expected)
    }
}
