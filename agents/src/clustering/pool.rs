//! The counts a CRP clustering moves around: one state's ([`StateCounts`]) and one type's
//! pooled ones (or a candidate half of a split), with their collapsed Dirichlet-multinomial
//! likelihoods.

use super::dirichlet_multinomial::{ln_gamma, ln_marginal};
use crate::model::CountTable;
use crate::model::RamSpec;
use serde::{Deserialize, Serialize};

/// The non-zero counts of one state: what every score reads.
#[derive(Debug, Clone, Default)]
pub struct StateCounts {
    /// `(a, o, n_sao)` with `n_sao > 0`.
    pub(super) entries: Vec<(usize, usize, f64)>,
    /// `(a, n_sa)` with `n_sa > 0`.
    pub(super) visits: Vec<(usize, f64)>,
}

impl StateCounts {
    /// The non-zero counts of `s`.
    pub fn of(counts: &CountTable, s: usize) -> Self {
        let na = counts.spec().n_actions;
        let mut out = StateCounts::default();
        for a in 0..na {
            let mut n_sa = 0.0;
            for (o, &c) in counts.row(s, a).iter().enumerate() {
                if c > 0.0 {
                    out.entries.push((a, o, c));
                    n_sa += c;
                }
            }
            if n_sa > 0.0 {
                out.visits.push((a, n_sa));
            }
        }
        out
    }

    /// No data at all.
    pub fn is_empty(&self) -> bool {
        self.visits.is_empty()
    }
}

/// Pooled counts of one type (or a candidate half of a split).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(super) struct Pool {
    /// States in it.
    pub(super) size: usize,
    /// `N_kao`, `A x H`.
    pub(super) counts: Vec<f64>,
    /// `N_ka`, `A`.
    pub(super) visits: Vec<f64>,
}

impl Pool {
    pub(super) fn empty(spec: &RamSpec) -> Self {
        Pool {
            size: 0,
            counts: vec![0.0; spec.n_actions * spec.n_outcomes],
            visits: vec![0.0; spec.n_actions],
        }
    }

    pub(super) fn add(&mut self, x: &StateCounts, h: usize, sign: f64) {
        for &(a, o, c) in &x.entries {
            self.counts[a * h + o] = (self.counts[a * h + o] + sign * c).max(0.0);
        }
        for &(a, n) in &x.visits {
            self.visits[a] = (self.visits[a] + sign * n).max(0.0);
        }
        if sign > 0.0 {
            self.size += 1;
        } else {
            self.size -= 1;
        }
    }

    pub(super) fn absorb(&mut self, other: &Pool) {
        self.size += other.size;
        self.counts
            .iter_mut()
            .zip(&other.counts)
            .for_each(|(a, b)| *a += b);
        self.visits
            .iter_mut()
            .zip(&other.visits)
            .for_each(|(a, b)| *a += b);
    }

    /// `ln p(n_s | N_k)`: the collapsed predictive of the state's counts (Eq. DM ratio).
    pub(super) fn ln_predictive(&self, x: &StateCounts, h: usize, beta: f64) -> f64 {
        let hb = h as f64 * beta;
        let mut out = 0.0;
        for &(a, n) in &x.visits {
            out += ln_gamma(hb + self.visits[a]) - ln_gamma(hb + self.visits[a] + n);
        }
        for &(a, o, c) in &x.entries {
            let base = beta + self.counts[a * h + o];
            out += ln_gamma(base + c) - ln_gamma(base);
        }
        out
    }

    /// `sum_a ln DM(N_ka. | beta)`.
    pub(super) fn ln_marginal(&self, h: usize, beta: f64) -> f64 {
        self.counts
            .chunks(h)
            .zip(&self.visits)
            .filter(|(_, &v)| v > 0.0)
            .map(|(row, _)| ln_marginal(row, beta))
            .sum()
    }
}
