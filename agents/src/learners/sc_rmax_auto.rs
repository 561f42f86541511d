//! SC-Rmax with the number of types learned: the CRP mixture of
//! [`crate::clustering::CrpClustering`] (the paper's future work, "parameter-less state
//! clustering") chooses `K`, and SC-Rmax's EM ([`crate::learners::ScRmax`]) fits the types at
//! that `K` and plans. Types are born when a site's data fits no existing type and die when
//! their last site leaves.
//!
//! ## Why two fits
//! The CRP's greedy MAP moves on the collapsed posterior are a good judge of how many types
//! the data hold (a split or a merge is kept only when it raises `ln p(z | n)`), and a poor
//! judge of which site has which when each has a handful of samples. With one sample per
//! pair on the paper's grid, its partition scores a mean ARI of 0.18 against the truth over
//! four draws, and EM at the same `K` 0.33 (the test
//! `em_at_the_crps_k_types_thin_data_better_than_the_crps_own_partition`). So the CRP
//! judges `K`, and EM, with its damped online sweeps, restarts and the neighbour coupling,
//! gives the memberships, the laws and the plan: with `K` right, `auto` is told `K`. EM
//! also proposes partitions with one more type for the CRP to judge (step 3).
//!
//! ## Sites
//! The clustering's items are the sites of the environment ([`crate::model::Sites`]: a
//! state on the grid, a cell on the snake), read from the counts folded per site and per
//! (frame, action) ([`CountTable::fold_sites`]). On the snake the CRP tells the types apart
//! by the displacement moments under the Normal-Inverse-Wishart prior
//! (`CrpConfig::relocation_prior`), the same prior as SC-Rmax's Gaussian likelihood.
//!
//! ## Each update
//! 1. Re-pool every CRP type from the counts under the current assignment (`O(S A H)`).
//! 2. Reassign the sites whose counts changed since the last update (greedy MAP move).
//! 3. Every `split_merge_every` updates: merge pass, split pass, then an EM proposal of one
//!    type more: SC-Rmax fitted afresh at `K + 1` (as a restart fits), its partition kept
//!    when the CRP's posterior `ln p(z | n)` scores it higher than the CRP's own. The
//!    posterior stays the judge of `K`; EM only proposes, and it finds a new type from a
//!    global refit where the split move can only halve one type.
//! 4. Every `full_sweep_every` updates, and after any merge or split: reassign every site.
//! 5. When the CRP's `K` differs from the fit's, refit SC-Rmax at the new `K` from the CRP's
//!    partition ([`ScRmax::refit_from_partition`]).
//! 6. SC-Rmax's own update: a damped EM sweep, its restart test, the model and the plan.
//!
//! ## Why `auto` probes (Eq. B3)
//! The CRP opens a type only when the data pay for it. Two close terrains, sampled on
//! different actions (one on the goal route's action, the other on everything else), never
//! do: their merged type knows every action, so told K's exploration never sends the agent
//! back to try the route's action on the other terrain's states. `auto` therefore explores
//! with the coherence probe ([`crate::learners::Exploration::probing`]): every identified
//! state tries each action a few times itself. On the 8-type grid that takes `K` from 7 to 8
//! on the seeds where it was 7 (`docs/exploration.md`, "The coherence probe"). Told `K`
//! does without it: it cannot change `K`, and the probe delays its policy.
//!
//! ## Hyperparameters (defaults chosen on principle, not tuned; `fig3 --k-sweep` measures them)
//! - `alpha = 1`, `beta = 0.5`: see [`CrpConfig`]. Both enter a decision as a constant against
//!   log-likelihood ratios that grow with the samples of a site, so they govern only sites
//!   with a handful of samples.
//! - SC-Rmax's: those of told `K` ([`ScRmaxConfig::new`]), the same `m`, `tau`, restarts and
//!   exploration, so that `auto` and told `K` differ only in where `K` comes from.
//! - Full sweep every 20 updates: assignments of sites whose data did not change go stale
//!   only by how much their types moved in 20 samples; the sweep costs `O(S K (A + nnz))`
//!   log-Gamma calls, about a planning update on the 2048-state space.
//! - Split/merge every 100 updates: SC-Rmax's restart period, so both get the same chance
//!   to leave a local optimum.

use crate::clustering::{CrpClustering, CrpConfig};
use crate::learners::{Learner, OutcomeLikelihood, ScRmax, ScRmaxConfig};
use crate::learners::{TypeEvidence, UpdateStats};
use crate::model::CountTable;
use crate::model::EnvSpec;
use crate::model::RamError;
use crate::model::Sites;
use crate::model::Transition;
use crate::planning::Planner;
use serde::{Deserialize, Serialize};

/// Hyperparameters of SC-Rmax with learned `K`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ScRmaxAutoConfig {
    /// SC-Rmax's, for the fit at the CRP's `K`; `n_types` is the `K` before any data (1).
    pub types: ScRmaxConfig,
    /// The CRP mixture's `alpha`, `beta` and relocation prior.
    pub crp: CrpConfig,
    /// Reassign every site every this many updates (the others reassign changed sites only).
    pub full_sweep_every: usize,
    /// Try merges and splits every this many updates.
    pub split_merge_every: usize,
}

impl ScRmaxAutoConfig {
    /// Defaults for threshold `m` and seed `seed`: told K's SC-Rmax defaults
    /// ([`ScRmaxConfig::new`]) with the coherence probe ([`ScRmaxConfig::probing`]; module
    /// docs), the CRP defaults of [`CrpConfig`], a full sweep every 20
    /// updates and a split/merge test every 100 (SC-Rmax's restart period).
    pub fn new(m: f64, seed: u64) -> Self {
        ScRmaxAutoConfig {
            types: ScRmaxConfig::new(1, m, seed).probing(),
            crp: CrpConfig::default(),
            full_sweep_every: 20,
            split_merge_every: 100,
        }
    }

    /// The same configuration with outcome likelihood `likelihood`, for both fits: SC-Rmax's
    /// ([`ScRmaxConfig::with_likelihood`]) and the CRP's relocation prior.
    pub fn with_likelihood(self, likelihood: OutcomeLikelihood) -> Self {
        let relocation_prior = match likelihood {
            OutcomeLikelihood::Categorical => None,
            OutcomeLikelihood::Gaussian(prior) => Some(prior),
        };
        ScRmaxAutoConfig {
            types: self.types.with_likelihood(likelihood),
            crp: CrpConfig {
                relocation_prior,
                ..self.crp
            },
            ..self
        }
    }
}

/// The SC-Rmax learner with a CRP prior over the types.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScRmaxAuto {
    cfg: ScRmaxAutoConfig,
    /// Which states share a type, and their frames.
    sites: Sites,
    /// The clustering of the sites: it chooses `K`.
    clustering: CrpClustering,
    /// Sites whose counts changed since the last update.
    changed: Vec<bool>,
    /// SC-Rmax at the clustering's `K`: it holds the counts, fits the types and plans.
    fit: ScRmax,
    updates: usize,
}

impl ScRmaxAuto {
    /// A fresh learner: one type until the first data.
    pub fn new(env: &EnvSpec, cfg: ScRmaxAutoConfig) -> Result<Self, RamError> {
        let valid = cfg.crp.concentration > 0.0
            && cfg.crp.prior_strength > 0.0
            && cfg.full_sweep_every > 0
            && cfg.split_merge_every > 0;
        if !valid {
            return Err(RamError::InvalidModel(format!(
                "SC-Rmax (auto K) needs alpha > 0, beta > 0 and positive periods (got {cfg:?})"
            )));
        }
        let agree = match (&cfg.types.likelihood, &cfg.crp.relocation_prior) {
            (OutcomeLikelihood::Categorical, None) => true,
            (OutcomeLikelihood::Gaussian(a), Some(b)) => a == b,
            _ => false,
        };
        if !agree {
            return Err(RamError::InvalidModel(
                "SC-Rmax (auto K): the CRP's relocation prior and SC-Rmax's likelihood must \
                 agree (set both with ScRmaxAutoConfig::with_likelihood)"
                    .into(),
            ));
        }
        // SC-Rmax validates the prior the two share.
        let fit = ScRmax::new(env, cfg.types)?;
        let sites = env.sites.clone();
        let site_spec = *fit.counts().fold_sites(&sites)?.spec();
        Ok(ScRmaxAuto {
            cfg,
            clustering: CrpClustering::new(site_spec, cfg.crp),
            changed: vec![false; sites.n_sites()],
            sites,
            fit,
            updates: 0,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &ScRmaxAutoConfig {
        &self.cfg
    }

    /// The clustering that chooses `K`.
    pub fn clustering(&self) -> &CrpClustering {
        &self.clustering
    }

    /// Steps 1-4 of the module docs; returns the reassignment passes and EM sweeps run.
    fn recluster(&mut self) -> usize {
        let folded;
        let counts = if self.sites.is_per_state() {
            self.fit.counts()
        } else {
            folded = self
                .fit
                .counts()
                .fold_sites(&self.sites)
                .expect("the sites were built for these counts");
            &folded
        };
        self.clustering.repool(counts);
        let changed: Vec<usize> = (0..self.changed.len())
            .filter(|&g| self.changed[g])
            .collect();
        self.changed.fill(false);
        self.clustering.sweep(counts, &changed);
        let mut sweeps = 1;
        let mut grown = None;
        let mut full = self.updates.is_multiple_of(self.cfg.full_sweep_every);
        if self.updates.is_multiple_of(self.cfg.split_merge_every) {
            let moves = self.clustering.merge_pass() + self.clustering.split_pass(counts);
            let (proposal, em) = propose_one_more_type(&self.clustering, &self.fit, counts);
            sweeps += em;
            full |= moves > 0 || proposal.is_some();
            if let Some((clustering, fit)) = proposal {
                self.clustering = clustering;
                grown = fit;
            }
        }
        if full {
            self.clustering.full_sweep(counts);
            sweeps += 1;
        }
        if let Some(fit) = grown {
            self.fit = fit;
        }
        sweeps
    }

    fn mark_changed(&mut self, counts: &CountTable) {
        let per_state = counts.spec().n_actions * counts.spec().n_outcomes;
        for (s, row) in counts.as_slice().chunks(per_state).enumerate() {
            if row.iter().any(|&c| c > 0.0) {
                self.changed[self.sites.site(s)] = true;
            }
        }
    }
}

impl Learner for ScRmaxAuto {
    fn name(&self) -> &'static str {
        "sc_rmax_auto"
    }

    fn observe(&mut self, t: &Transition, weight: f64) -> Result<(), RamError> {
        self.fit.observe(t, weight)?;
        self.changed[self.sites.site(t.state as usize)] = true;
        Ok(())
    }

    fn observe_counts(&mut self, counts: &CountTable, weight: f64) -> Result<(), RamError> {
        self.fit.observe_counts(counts, weight)?;
        self.mark_changed(counts);
        Ok(())
    }

    fn replace_counts(&mut self, counts: CountTable) -> Result<(), RamError> {
        self.fit.replace_counts(counts)?;
        self.changed.fill(true);
        Ok(())
    }

    fn counts(&self) -> &CountTable {
        self.fit.counts()
    }

    /// Steps 1-6 of the module docs.
    fn update(&mut self) -> UpdateStats {
        self.updates += 1;
        let mut sweeps = self.recluster();
        let k = self.clustering.n_types().max(1);
        if k != self.fit.n_types() {
            sweeps += self
                .fit
                .refit_from_partition(self.clustering.assignment(), k);
        }
        let mut stats = self.fit.update();
        stats.em_sweeps += sweeps;
        stats
    }

    fn planner(&self) -> &Planner {
        self.fit.planner()
    }

    fn known_pairs(&self) -> &[f64] {
        self.fit.known_pairs()
    }

    fn types(&self) -> Vec<u32> {
        self.fit.types()
    }

    /// `K`: the fit's, which follows the CRP's (1 before any data).
    fn n_types(&self) -> usize {
        self.fit.n_types()
    }

    fn outcome_probs(&self, s: usize, a: usize, out: &mut [f64]) {
        self.fit.outcome_probs(s, a, out)
    }

    fn type_evidence(&self, s: usize) -> Option<TypeEvidence> {
        self.fit.type_evidence(s)
    }
}

/// Step 3's EM proposal: SC-Rmax fitted afresh at one type more than the CRP has
/// ([`ScRmax::fresh_fit_at`]), its partition of the sites scored by the CRP's posterior
/// `ln p(z | n)`. When it scores higher than the CRP's own partition, the clustering that
/// adopts it, with the fit when the adopted partition kept every type; and the EM sweeps
/// spent. `counts` are the counts folded per site.
fn propose_one_more_type(
    clustering: &CrpClustering,
    fit: &ScRmax,
    counts: &CountTable,
) -> (Option<(CrpClustering, Option<ScRmax>)>, usize) {
    let k = clustering.n_types();
    if k == 0 {
        return (None, 0);
    }
    let (Some(bigger), sweeps) = fit.fresh_fit_at(k + 1) else {
        return (None, 0);
    };
    let mut trial = clustering.clone();
    trial.adopt(counts, &bigger.site_types());
    if trial.log_posterior() <= clustering.log_posterior() + 1e-9 {
        return (None, sweeps);
    }
    let whole = trial.n_types() == bigger.n_types();
    (Some((trial, whole.then_some(bigger))), sweeps)
}
