//! The data a CRP clustering moves around: one state's ([`StateCounts`]) and one type's
//! pooled ones (or a candidate half of a split), with their collapsed likelihoods:
//! Dirichlet-multinomial on the outcome counts, or Normal-Inverse-Wishart on the displacement
//! moments when the clustering scores relocations ([`super::CrpConfig::relocation_prior`]).

use super::crp::CrpConfig;
use super::dirichlet_multinomial::{ln_gamma, ln_marginal};
use crate::model::CountTable;
use crate::model::Moments;
use crate::model::RamSpec;
use serde::{Deserialize, Serialize};

/// The non-zero counts of one state: what every score reads.
#[derive(Debug, Clone, Default)]
pub struct StateCounts {
    /// `(a, o, n_sao)` with `n_sao > 0`.
    pub(super) entries: Vec<(usize, usize, f64)>,
    /// `(a, n_sa)` with `n_sa > 0`.
    pub(super) visits: Vec<(usize, f64)>,
    /// `(a, moments_sa)` with some weight.
    pub(super) moments: Vec<(usize, Moments)>,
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
            let m = counts.moments().get(s, a);
            if m.weight > 0.0 {
                out.moments.push((a, *m));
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
    /// Pooled displacement moments, `A`.
    pub(super) moments: Vec<Moments>,
}

impl Pool {
    pub(super) fn empty(spec: &RamSpec) -> Self {
        Pool {
            size: 0,
            counts: vec![0.0; spec.n_actions * spec.n_outcomes],
            visits: vec![0.0; spec.n_actions],
            moments: vec![Moments::default(); spec.n_actions],
        }
    }

    pub(super) fn add(&mut self, x: &StateCounts, h: usize, sign: f64) {
        for &(a, o, c) in &x.entries {
            self.counts[a * h + o] = (self.counts[a * h + o] + sign * c).max(0.0);
        }
        for &(a, n) in &x.visits {
            self.visits[a] = (self.visits[a] + sign * n).max(0.0);
        }
        for (a, m) in &x.moments {
            let pooled = &mut self.moments[*a];
            pooled.add_weighted(m, sign);
            // What is left after removing the last sample is rounding: clear it.
            if pooled.weight < 1e-9 {
                *pooled = Moments::default();
            }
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
        self.moments
            .iter_mut()
            .zip(&other.moments)
            .for_each(|(a, b)| a.add_weighted(b, 1.0));
    }

    /// `ln p(x_s | X_k)`: the collapsed predictive of the state's data, the ratio of
    /// marginals `p(X_k + x_s) / p(X_k)` (Eq. DM on counts, Eq. NIW on moments).
    pub(super) fn ln_predictive(&self, x: &StateCounts, h: usize, cfg: &CrpConfig) -> f64 {
        if let Some(prior) = &cfg.relocation_prior {
            return x
                .moments
                .iter()
                .map(|(a, m)| {
                    let mut joint = self.moments[*a];
                    joint.add_weighted(m, 1.0);
                    prior.ln_marginal(&joint) - prior.ln_marginal(&self.moments[*a])
                })
                .sum();
        }
        let beta = cfg.prior_strength;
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

    /// `sum_a ln DM(N_ka. | beta)`, or `sum_a ln NIW(moments_ka)` when scoring relocations.
    pub(super) fn ln_marginal(&self, h: usize, cfg: &CrpConfig) -> f64 {
        if let Some(prior) = &cfg.relocation_prior {
            return self.moments.iter().map(|m| prior.ln_marginal(m)).sum();
        }
        let beta = cfg.prior_strength;
        self.counts
            .chunks(h)
            .zip(&self.visits)
            .filter(|(_, &v)| v > 0.0)
            .map(|(row, _)| ln_marginal(row, beta))
            .sum()
    }
}
