//! The interface shared by every learner (Rmax, the RAM-Rmax oracle, SC-Rmax): feed it
//! transitions or whole count tables, ask it to update, read its policy and what it knows.

use crate::learners::TypeEvidence;
use crate::model::CountTable;
use crate::model::RamError;
use crate::model::Transition;
use crate::model::{ActionId, RamSpec};
use crate::planning::{mean_over_actions, PlanStats, Planner};
use serde::{Deserialize, Serialize};

/// What one [`Learner::update`] did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct UpdateStats {
    /// EM sweeps run (0 for learners without EM).
    pub em_sweeps: usize,
    /// Value-iteration sweeps run.
    pub plan_sweeps: usize,
    /// Bellman residual at the end of planning.
    pub residual: f64,
}

impl UpdateStats {
    /// The stats of an update that spent `em_sweeps` on its model, then planned.
    pub fn after(em_sweeps: usize, plan: PlanStats) -> Self {
        UpdateStats {
            em_sweeps,
            plan_sweeps: plan.sweeps,
            residual: plan.residual,
        }
    }
}

/// A model-based learner over a relocation action model.
pub trait Learner {
    /// Short stable name: `rmax`, `ram_rmax_oracle`, `sc_rmax`.
    fn name(&self) -> &'static str;

    /// The sizes of the model it learns.
    fn spec(&self) -> &RamSpec {
        self.counts().spec()
    }

    /// Adds one transition with weight `weight` (1 for a plain sample) to the counts.
    /// Invalid input returns an error and leaves the learner untouched.
    fn observe(&mut self, t: &Transition, weight: f64) -> Result<(), RamError>;

    /// Adds a whole count table with weight `weight`: `n <- n + w n_other`.
    fn observe_counts(&mut self, counts: &CountTable, weight: f64) -> Result<(), RamError>;

    /// Replaces the counts (for a caller that re-merges its sources under new weights).
    fn replace_counts(&mut self, counts: CountTable) -> Result<(), RamError>;

    /// The counts it rests on.
    fn counts(&self) -> &CountTable;

    /// Re-estimates the model from the counts and re-plans, warm-started.
    fn update(&mut self) -> UpdateStats;

    /// The planner of the last update (values, greedy policy).
    fn planner(&self) -> &Planner;

    /// The known-ness `c_sa` in `[0, 1]` of every state-action (`S x A`) that planning used.
    fn known_pairs(&self) -> &[f64];

    /// The greedy action of every state (from the last update).
    fn policy(&self) -> &[ActionId] {
        &self.planner().policy
    }

    /// The optimistic state values of the last update.
    fn values(&self) -> &[f64] {
        &self.planner().values
    }

    /// Per-state known-ness in `[0, 1]`: the mean of `c_sa` over actions.
    fn knownness(&self) -> Vec<f64> {
        mean_over_actions(self.known_pairs(), self.spec().n_actions)
    }

    /// The most likely type of every state (for Rmax, which has no types: all 0).
    fn types(&self) -> Vec<u32>;

    /// The number of types the model currently uses.
    fn n_types(&self) -> usize;

    /// Writes the learned `P(o | s, a)` into `out` (length `H`). Pairs without data get the
    /// learner's prior guess; callers pass valid indices.
    fn outcome_probs(&self, s: usize, a: usize, out: &mut [f64]);

    /// What the learner knows about state `s`'s type; `None` for a learner with no types to
    /// learn (Rmax, the known-type oracle).
    fn type_evidence(&self, _s: usize) -> Option<TypeEvidence> {
        None
    }
}
