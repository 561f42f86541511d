//! SC-Rmax with the number of types learned: Rmax over a relocation action model whose state
//! types come from the CRP mixture of [`crate::clustering::CrpClustering`] (the paper's future work, "parameter-less
//! state clustering"). Types are born when a state's data fits no existing type and die when
//! their last state leaves.
//!
//! ## Sites
//! The clustering's items are the sites of the environment ([`crate::model::Sites`]: a
//! state on the grid, a cell on the snake), read from the counts folded per site and per
//! (frame, action) ([`CountTable::fold_sites`]); a state plans with its site's type's law in
//! its frame. On the snake the types are told apart by the displacement moments under the
//! Normal-Inverse-Wishart prior (`CrpConfig::relocation_prior`), in place of the
//! Dirichlet-multinomial; the pooled counts remain the planning law. Below, "state" reads
//! "site" for everything the clustering does.
//!
//! ## Each update
//! 1. Re-pool every type from the counts under the current assignment (`O(S A H)`).
//! 2. Reassign the states whose counts changed since the last update (greedy MAP move).
//! 3. Every `split_merge_every` updates: merge pass, then split pass.
//! 4. Every `full_sweep_every` updates, and after any merge or split: reassign every state
//!    (this also refreshes every state's confidence against the types as they are now).
//! 5. Rebuild `P(o | s, a)` and the known-ness from the clustering as it is now, and re-plan.
//!
//! Step 5 rebuilds both tables from scratch, so nothing sized or indexed by `K` survives an
//! update: a type that was born, merged or deleted is never read through a stale index.
//!
//! ## Model and known-ness
//! - A state with type `k`: `P(o | s, a) = (beta + N_kao) / (H beta + N_ka)` (the type's
//!   posterior mean). A state without data: the CRP prior predictive mixture.
//! - `c_sa = [s identified] [N_{z_s a} >= m]`: the state's type is identified and that
//!   type's action model has `m` samples, the same `m` as Rmax and SC-Rmax. A state alone in
//!   its type is known exactly when Rmax would know it. Identified, as in SC-Rmax, follows
//!   [`crate::learners::Exploration`]: in `rmax-state` the likelihood-only posterior of the
//!   state's type against every other type and a new one is at least `tau`; in
//!   `model-bonus` (the default) a new type is improbable (`nov_s`, its share of that
//!   posterior) and the state's type has at least `tau` of what is left, `conf_s / (1 - nov_s)`.
//!   The CRP merges types that agree, so there is no predictive spread to weigh: a state is
//!   held to its type's posterior.

//!
//! ## Hyperparameters (defaults chosen on principle, not tuned; `fig3 --k-sweep` measures them)
//! - `alpha = 1`, `beta = 0.5`: see [`CrpConfig`]. Both enter a decision as a constant against
//!   log-likelihood ratios that grow with the samples of a state, so they govern only states
//!   with a handful of samples, and those are not known until their type is identified anyway.
//! - `tau = 0.95` on the posterior of the state's own type (SC-Rmax thresholds an entropy
//!   instead, whose meaning changes with `K`; a probability does not).
//! - Full sweep every 20 updates: confidences of states whose data did not change go stale
//!   only by how much their types moved in 20 samples; the sweep costs `O(S K (A + nnz))`
//!   log-Gamma calls, about a planning update on the 2048-state space.
//! - Split/merge every 100 updates: SC-Rmax's restart period, so both learners get the same
//!   chance to leave a local optimum.

use crate::clustering::{CrpClustering, CrpConfig, UNASSIGNED};
use crate::learners::{Exploration, ExplorationMode, Learner, PlanningTables};
use crate::learners::{TypeEvidence, UpdateStats};
use crate::model::CountTable;
use crate::model::EnvSpec;
use crate::model::RamError;
use crate::model::Sites;
use crate::model::Transition;
use crate::planning::Planner;
use crate::planning::ValueIteration;
use serde::{Deserialize, Serialize};

/// Hyperparameters of SC-Rmax with learned `K`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ScRmaxAutoConfig {
    /// Known-ness threshold on pooled type-action counts.
    pub m: f64,
    /// The CRP mixture's `alpha` and `beta`.
    pub crp: CrpConfig,
    /// Membership threshold `tau` on `conf_s`.
    pub membership_threshold: f64,
    /// Reassign every state every this many updates (the others reassign changed states only).
    pub full_sweep_every: usize,
    /// Try merges and splits every this many updates.
    pub split_merge_every: usize,
    /// How unknown pairs are valued, and when a state's type is identified.
    pub exploration: Exploration,
    /// Planning stopping rule.
    pub vi: ValueIteration,
}

impl ScRmaxAutoConfig {
    /// Defaults for threshold `m`: the CRP defaults of [`CrpConfig`], `tau = 0.95`, a full
    /// sweep every 20 updates and a split/merge test every 100 (SC-Rmax's restart period).
    pub fn new(m: f64) -> Self {
        ScRmaxAutoConfig {
            m,
            crp: CrpConfig::default(),
            membership_threshold: 0.95,
            full_sweep_every: 20,
            split_merge_every: 100,
            exploration: Exploration::default(),
            vi: ValueIteration::default(),
        }
    }
}

/// The SC-Rmax learner with a CRP prior over the types.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScRmaxAuto {
    cfg: ScRmaxAutoConfig,
    counts: CountTable,
    /// Which states share a type, and their frames.
    sites: Sites,
    /// The clustering of the sites.
    clustering: CrpClustering,
    /// Sites whose counts changed since the last update.
    changed: Vec<bool>,
    /// `P(o | s, a)`, `c_sa`, `b_sa` and the held identifications.
    tables: PlanningTables,
    updates: usize,
    planner: Planner,
}

impl ScRmaxAuto {
    /// A fresh learner: no types until the first data.
    pub fn new(env: &EnvSpec, cfg: ScRmaxAutoConfig) -> Result<Self, RamError> {
        cfg.exploration.validate().map_err(RamError::InvalidModel)?;
        let valid = cfg.crp.concentration > 0.0
            && cfg.crp.prior_strength > 0.0
            && cfg.m.is_finite()
            && (0.0..=1.0).contains(&cfg.membership_threshold)
            && cfg.full_sweep_every > 0
            && cfg.split_merge_every > 0;
        if !valid {
            return Err(RamError::InvalidModel(format!(
                "SC-Rmax (auto K) needs alpha > 0, beta > 0, a finite m, 0 <= tau <= 1 and positive periods (got {cfg:?})"
            )));
        }
        if let Some(prior) = &cfg.crp.relocation_prior {
            prior.validate().map_err(RamError::InvalidModel)?;
        }
        let spec = *env.ram.spec();
        let sites = env.sites.clone();
        let counts = CountTable::new(spec);
        let site_spec = *counts.fold_sites(&sites)?.spec();
        Ok(ScRmaxAuto {
            cfg,
            counts,
            clustering: CrpClustering::new(site_spec, cfg.crp),
            changed: vec![false; sites.n_sites()],
            sites,
            tables: PlanningTables::new(spec),
            updates: 0,
            planner: Planner::new(env, cfg.vi),
        })
    }

    /// The configuration.
    pub fn config(&self) -> &ScRmaxAutoConfig {
        &self.cfg
    }

    /// The clustering behind the model.
    pub fn clustering(&self) -> &CrpClustering {
        &self.clustering
    }

    /// Steps 1-4 of the module docs; returns the number of reassignment passes run.
    fn recluster(&mut self) -> usize {
        let folded;
        let counts = if self.sites.is_per_state() {
            &self.counts
        } else {
            folded = self
                .counts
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
        let mut passes = 1;
        let mut full = self.updates.is_multiple_of(self.cfg.full_sweep_every);
        if self.updates.is_multiple_of(self.cfg.split_merge_every) {
            let moves = self.clustering.merge_pass() + self.clustering.split_pass(counts);
            full |= moves > 0;
        }
        if full {
            self.clustering.full_sweep(counts);
            passes += 1;
        }
        passes
    }

    /// Step 5: `P(o | s, a)`, `c_sa` and `b_sa` for every pair, from the clustering as it
    /// is now: state `s` reads its site's type in its frame, columns `f(s) A + a`.
    fn refresh_model(&mut self) {
        let spec = *self.counts.spec();
        let (na, h) = (spec.n_actions, spec.n_outcomes);
        // Per (frame, action): `F A` columns of the site clustering.
        let fa = self.sites.n_frames() * na;
        let mut prior = vec![0.0; fa * h];
        for (a, row) in prior.chunks_mut(h).enumerate() {
            self.clustering.prior_law(a, row);
        }
        let mut laws = vec![0.0; self.clustering.n_types() * fa * h];
        for (ka, row) in laws.chunks_mut(h).enumerate() {
            self.clustering.type_law(ka / fa, ka % fa, row);
        }
        let rule = self.cfg.exploration.rule(
            self.cfg.membership_threshold,
            self.cfg.m,
            self.planner.backup.r_max(),
        );
        let mut type_visits = vec![0.0; na];
        for s in 0..spec.n_states {
            let (g, f) = (self.sites.site(s), self.sites.frame(s));
            let z = self.clustering.assignment()[g];
            let p = self.tables.laws_mut(s);
            let evidence = if z == UNASSIGNED {
                p.copy_from_slice(&prior[f * na * h..(f + 1) * na * h]);
                type_visits.fill(0.0);
                TypeEvidence {
                    confidence: 0.0,
                    novelty: 1.0,
                    spread: f64::INFINITY,
                }
            } else {
                let k = z as usize;
                let i = (k * fa + f * na) * h;
                p.copy_from_slice(&laws[i..i + na * h]);
                for (a, v) in type_visits.iter_mut().enumerate() {
                    *v = self.clustering.type_visits(k, f * na + a);
                }
                self.evidence(g)
            };
            self.tables
                .judge_state(&rule, s, &evidence, z, &self.counts, &type_visits);
        }
    }

    /// What the learner knows about site `g`'s type (module docs): in `rmax-state` the
    /// confidence is the posterior of its type against every option, in `model-bonus`
    /// against the existing types.
    fn evidence(&self, g: usize) -> TypeEvidence {
        let (conf, novelty) = (self.clustering.confidence(g), self.clustering.novelty(g));
        let confidence = match self.cfg.exploration.mode {
            ExplorationMode::RmaxState => conf,
            ExplorationMode::ModelBonus if novelty < 1.0 => (conf / (1.0 - novelty)).min(1.0),
            ExplorationMode::ModelBonus => 0.0,
        };
        TypeEvidence {
            confidence,
            novelty,
            spread: f64::INFINITY,
        }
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
        self.counts.observe(t, weight)?;
        self.changed[self.sites.site(t.state as usize)] = true;
        Ok(())
    }

    fn observe_counts(&mut self, counts: &CountTable, weight: f64) -> Result<(), RamError> {
        self.counts.add_weighted(counts, weight)?;
        self.mark_changed(counts);
        Ok(())
    }

    fn replace_counts(&mut self, counts: CountTable) -> Result<(), RamError> {
        self.counts.spec().check_same(counts.spec())?;
        self.counts = counts;
        self.changed.fill(true);
        Ok(())
    }

    fn counts(&self) -> &CountTable {
        &self.counts
    }

    fn update(&mut self) -> UpdateStats {
        self.updates += 1;
        let em_sweeps = self.recluster();
        self.refresh_model();
        let plan = self.tables.replan(&self.cfg.exploration, &mut self.planner);
        UpdateStats::after(em_sweeps, plan)
    }

    fn planner(&self) -> &Planner {
        &self.planner
    }

    fn known_pairs(&self) -> &[f64] {
        self.tables.known()
    }

    /// A state without data gets the largest type (the CRP's most likely table for it), or 0
    /// before any data.
    fn types(&self) -> Vec<u32> {
        let sizes = self.clustering.sizes();
        let largest = (0..sizes.len()).fold(0, |b, k| if sizes[k] > sizes[b] { k } else { b });
        let assignment = self.clustering.assignment();
        (0..self.counts.spec().n_states)
            .map(|s| match assignment[self.sites.site(s)] {
                UNASSIGNED => largest as u32,
                z => z,
            })
            .collect()
    }

    /// `K`, or 1 before any data (every state then shares the prior).
    fn n_types(&self) -> usize {
        self.clustering.n_types().max(1)
    }

    fn outcome_probs(&self, s: usize, a: usize, out: &mut [f64]) {
        self.tables.outcome_probs(s, a, out)
    }

    fn type_evidence(&self, s: usize) -> Option<TypeEvidence> {
        Some(self.evidence(self.sites.site(s)))
    }
}
