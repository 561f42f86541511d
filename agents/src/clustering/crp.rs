//! Parameter-less state clustering: a Chinese-restaurant-process (CRP) mixture of
//! Dirichlet-multinomial types, fitted by greedy MAP moves on the collapsed posterior.
//!
//! ## Model
//! Every visited state `s` sits at a table (type) `z_s`; the number of types `K` is not fixed.
//! - Prior over partitions (CRP with concentration `alpha`):
//!   `p(z) = alpha^K G(alpha) / G(alpha + N) prod_k G(n_k)`, `n_k` = states of type `k`.
//! - Type `k` has one categorical law per action, `T_k(a) ~ Dirichlet(beta)`, integrated out:
//!   with pooled counts `N_kao = sum_{s: z_s = k} n_sao`,
//!   `p(n | z) = prod_{k,a} DM(N_ka. | beta)` ([`super::ln_marginal`]).
//!
//! ## Moves (each one raises `ln p(z | n)`, so the fit never oscillates)
//! - **Reassignment** of a state `s` (the collapsed Gibbs conditional, maximised rather than
//!   sampled): remove `s`, then pick the best of
//!   `ln n_k + ln p(n_s | N_k)` for every existing type and `ln alpha + ln p(n_s | 0)` for a new one.
//!   A type that empties is deleted at once and the indices above it shift down, so no
//!   empty type is ever referenced. Ties keep the state where it was.
//! - **Merge** of two types when the posterior of the merged partition is higher:
//!   `Delta = ln G(n_k + n_l) - ln G(n_k) - ln G(n_l) - ln alpha + sum_a [ln DM(N_k + N_l) - ln DM(N_k) - ln DM(N_l)]`.
//! - **Split** of a type into two (`split_merge.rs`): seeds by farthest-first
//!   ([`super::farthest_first`]; on relocation means when scoring relocations) among its
//!   well-sampled members, the other members allocated one by one to the better half, two
//!   restricted reassignment sweeps, and the split kept when its `Delta` (the merge formula
//!   with the sign reversed) is positive. Greedy single-state moves alone cannot split a
//!   type whose members all fit it "on average"; this is the move that discovers a new type.
//!
//! The clustering names `K` and a partition; what a state's type is and how sure of it the
//! learner is comes from SC-Rmax's EM at that `K` ([`crate::learners::ScRmaxAuto`]).

use super::dirichlet_multinomial::ln_gamma;
use super::farthest_first::state_total;
use super::normal_wishart::NormalWishart;
use super::pool::{Pool, StateCounts};
use crate::model::{CountTable, Moments, RamSpec};
use serde::{Deserialize, Serialize};

/// A state without data has no type.
pub const UNASSIGNED: u32 = u32::MAX;

/// Hyperparameters of the CRP mixture.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CrpConfig {
    /// CRP concentration `alpha`: the prior weight of a new type against an existing one of
    /// one state. It enters every decision only as `ln alpha` against likelihood ratios that
    /// grow linearly with the data, so it matters only for states with a handful of samples.
    pub concentration: f64,
    /// Dirichlet pseudo-count `beta` per outcome of every type-action law.
    pub prior_strength: f64,
    /// When set, types are told apart by the displacement moments under this
    /// Normal-Inverse-Wishart prior instead of by the outcome counts (the counts are still
    /// pooled: they are what planning uses).
    #[serde(default)]
    pub relocation_prior: Option<NormalWishart>,
}

impl Default for CrpConfig {
    /// `alpha = 1` (the neutral CRP: a new type is as likely a priori as joining a one-state
    /// type) and `beta = 0.5` (Jeffreys, the same pseudo-count as SC-Rmax's `alpha0`).
    fn default() -> Self {
        CrpConfig {
            concentration: 1.0,
            prior_strength: 0.5,
            relocation_prior: None,
        }
    }
}

/// The CRP clustering of the states of one count table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CrpClustering {
    pub(super) cfg: CrpConfig,
    pub(super) spec: RamSpec,
    /// `z_s`, or [`UNASSIGNED`].
    pub(super) assignment: Vec<u32>,
    /// One pool per type, in order of birth.
    pub(super) pools: Vec<Pool>,
}

impl CrpClustering {
    /// No state assigned, no type.
    pub fn new(spec: RamSpec, cfg: CrpConfig) -> Self {
        CrpClustering {
            cfg,
            spec,
            assignment: vec![UNASSIGNED; spec.n_states],
            pools: Vec::new(),
        }
    }

    /// The hyperparameters.
    pub fn config(&self) -> &CrpConfig {
        &self.cfg
    }

    /// The number of (non-empty) types `K`.
    pub fn n_types(&self) -> usize {
        self.pools.len()
    }

    /// `z_s` of every state ([`UNASSIGNED`] for states without data).
    pub fn assignment(&self) -> &[u32] {
        &self.assignment
    }

    /// States per type.
    pub fn sizes(&self) -> Vec<usize> {
        self.pools.iter().map(|p| p.size).collect()
    }

    /// Re-pools every type's counts and displacement moments from `counts` under the
    /// current assignment (the data of assigned states may have grown since). A state whose
    /// data vanished leaves its type. Cost `O(S A H)`.
    pub fn repool(&mut self, counts: &CountTable) {
        let h = self.spec.n_outcomes;
        for p in &mut self.pools {
            p.counts.fill(0.0);
            p.visits.fill(0.0);
            p.moments.fill(Moments::default());
        }
        let mut gone = Vec::new();
        for s in 0..self.spec.n_states {
            let k = self.assignment[s];
            if k == UNASSIGNED {
                continue;
            }
            let pool = &mut self.pools[k as usize];
            let mut any = false;
            for a in 0..self.spec.n_actions {
                let row = counts.row(s, a);
                for (o, &c) in row.iter().enumerate() {
                    pool.counts[a * h + o] += c;
                    pool.visits[a] += c;
                    any |= c > 0.0;
                }
                pool.moments[a].add_weighted(counts.moments().get(s, a), 1.0);
            }
            if !any {
                gone.push(s);
            }
        }
        for s in gone {
            let k = self.assignment[s] as usize;
            self.assignment[s] = UNASSIGNED;
            self.pools[k].size -= 1;
            if self.pools[k].size == 0 {
                self.remove_type(k);
            }
        }
    }

    /// Takes `partition` (a type per state, `UNASSIGNED` for none) as the assignment of the
    /// states with data in `counts`, and pools the types from them; a type left without a
    /// state is deleted and the types above it shift down. How a proposal from another fit
    /// of the same data ([`crate::learners::ScRmaxAuto`]) is scored with
    /// [`Self::log_posterior`].
    pub fn adopt(&mut self, counts: &CountTable, partition: &[u32]) {
        let kk = partition
            .iter()
            .filter(|&&z| z != UNASSIGNED)
            .map(|&z| z as usize + 1)
            .max()
            .unwrap_or(0);
        self.pools = vec![Pool::empty(&self.spec); kk];
        for (s, &z) in partition.iter().enumerate().take(self.spec.n_states) {
            self.assignment[s] = if z == UNASSIGNED || state_total(counts, s) == 0.0 {
                UNASSIGNED
            } else {
                self.pools[z as usize].size += 1;
                z
            };
        }
        for k in (0..kk).rev() {
            if self.pools[k].size == 0 {
                self.remove_type(k);
            }
        }
        self.repool(counts);
    }

    /// Greedy reassignment of each of `states`, in order; returns how many changed type.
    /// The types must be pooled from `counts` ([`Self::repool`]).
    pub fn sweep(&mut self, counts: &CountTable, states: &[usize]) -> usize {
        states.iter().filter(|&&s| self.reassign(counts, s)).count()
    }

    /// Reassigns every state with data (see [`Self::sweep`]).
    pub fn full_sweep(&mut self, counts: &CountTable) -> usize {
        let visited: Vec<usize> = (0..self.spec.n_states)
            .filter(|&s| self.assignment[s] != UNASSIGNED || state_total(counts, s) > 0.0)
            .collect();
        self.sweep(counts, &visited)
    }

    /// The reassignment move of the module docs for one state. Returns whether it moved.
    pub(super) fn reassign(&mut self, counts: &CountTable, s: usize) -> bool {
        let h = self.spec.n_outcomes;
        let x = StateCounts::of(counts, s);
        let before = self.assignment[s];
        let mut previous = None;
        if before != UNASSIGNED {
            let k = before as usize;
            self.pools[k].add(&x, h, -1.0);
            if self.pools[k].size == 0 {
                self.remove_type(k);
            } else {
                previous = Some(k);
            }
        }
        self.assignment[s] = UNASSIGNED;
        if x.is_empty() {
            return before != UNASSIGNED;
        }
        // Options 0..K are the existing types, K a new one.
        let kk = self.pools.len();
        let fresh = Pool::empty(&self.spec);
        let mut likelihood = Vec::with_capacity(kk + 1);
        for pool in &self.pools {
            likelihood.push(pool.ln_predictive(&x, h, &self.cfg));
        }
        likelihood.push(fresh.ln_predictive(&x, h, &self.cfg));
        let score = |j: usize| {
            let prior = if j == kk {
                self.cfg.concentration
            } else {
                self.pools[j].size as f64
            };
            prior.ln() + likelihood[j]
        };
        let mut best = previous.unwrap_or(kk);
        for j in 0..=kk {
            if score(j) > score(best) {
                best = j;
            }
        }
        if best == kk {
            self.pools.push(fresh);
        }
        self.pools[best].add(&x, h, 1.0);
        self.assignment[s] = best as u32;
        before != best as u32
    }

    /// Deletes the (empty) type `k`; the types above it shift down one index.
    pub(super) fn remove_type(&mut self, k: usize) {
        debug_assert_eq!(self.pools[k].size, 0);
        self.pools.remove(k);
        for z in &mut self.assignment {
            if *z != UNASSIGNED && *z as usize > k {
                *z -= 1;
            }
        }
    }

    /// `ln p(z, n)` up to a constant that no move changes:
    /// `K ln alpha + sum_k ln G(n_k) + sum_{k,a} ln DM(N_ka.)`.
    pub fn log_posterior(&self) -> f64 {
        let h = self.spec.n_outcomes;
        self.pools
            .iter()
            .map(|p| {
                self.cfg.concentration.ln() + ln_gamma(p.size as f64) + p.ln_marginal(h, &self.cfg)
            })
            .sum()
    }

    /// Checks the invariants every move keeps: every type has members, its size, pooled
    /// visits and pooled moment weights match the assignment, and no state references a missing type.
    pub fn check(&self, counts: &CountTable) -> Result<(), String> {
        let mut sizes = vec![0usize; self.pools.len()];
        for (s, &z) in self.assignment.iter().enumerate() {
            if z == UNASSIGNED {
                continue;
            }
            let k = z as usize;
            if k >= self.pools.len() {
                return Err(format!(
                    "state {s} references type {k} of {}",
                    self.pools.len()
                ));
            }
            sizes[k] += 1;
        }
        for (k, (pool, &n)) in self.pools.iter().zip(&sizes).enumerate() {
            if n == 0 || pool.size != n {
                return Err(format!("type {k}: size {} but {n} members", pool.size));
            }
            for a in 0..self.spec.n_actions {
                let want: f64 = (0..self.spec.n_states)
                    .filter(|&s| self.assignment[s] == k as u32)
                    .map(|s| counts.visits(s, a))
                    .sum();
                if (want - pool.visits[a]).abs() > 1e-6 * (1.0 + want) {
                    return Err(format!(
                        "type {k} action {a}: pooled {} want {want}",
                        pool.visits[a]
                    ));
                }
                let want: f64 = (0..self.spec.n_states)
                    .filter(|&s| self.assignment[s] == k as u32)
                    .map(|s| counts.moments().get(s, a).weight)
                    .sum();
                let pooled = pool.moments[a].weight;
                if (want - pooled).abs() > 1e-6 * (1.0 + want) {
                    return Err(format!(
                        "type {k} action {a}: pooled moment weight {pooled} want {want}"
                    ));
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::Transition;

    #[test]
    fn predictive_is_the_ratio_of_marginals_and_the_posterior_mean_for_one_count() {
        let spec = RamSpec::new(2, 2, 3);
        let mut counts = CountTable::new(spec);
        for (s, a, o, n) in [
            (0, 0, 0, 3),
            (0, 1, 2, 5),
            (1, 0, 0, 2),
            (1, 0, 1, 1),
            (1, 1, 2, 4),
        ] {
            for _ in 0..n {
                let t = Transition {
                    state: s,
                    action: a,
                    outcome: o,
                    reward: 0.0,
                    displacement: None,
                };
                counts.observe(&t, 1.0).unwrap();
            }
        }
        let (x0, x1) = (StateCounts::of(&counts, 0), StateCounts::of(&counts, 1));
        let mut pool = Pool::empty(&spec);
        pool.add(&x0, 3, 1.0);
        let cfg = CrpConfig::default();
        let before = pool.ln_marginal(3, &cfg);
        let got = pool.ln_predictive(&x1, 3, &cfg);
        pool.add(&x1, 3, 1.0);
        assert!((got - (pool.ln_marginal(3, &cfg) - before)).abs() < 1e-10);
        // One count of outcome 0 under action 0: (0.5 + 5) / (1.5 + 6).
        let one = StateCounts {
            entries: vec![(0, 0, 1.0)],
            visits: vec![(0, 1.0)],
            moments: Vec::new(),
        };
        let p = pool.ln_predictive(&one, 3, &cfg).exp();
        assert!((p - 5.5 / 7.5).abs() < 1e-12, "{p}");
    }
}
