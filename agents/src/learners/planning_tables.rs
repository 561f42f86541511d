//! What an SC-Rmax learner plans on, rebuilt at every update from its types: the outcome law
//! `P(o | s, a)`, the known-ness `c_sa`, the bonus `b_sa` (Eq. Q of
//! [`crate::planning::Backup`]) and the identification each state holds between updates
//! ([`crate::learners::ExplorationRule::identify`]).

use crate::clustering::state_total;
use crate::learners::{Exploration, ExplorationRule, TypeEvidence, NOT_IDENTIFIED};
use crate::model::{CountTable, RamSpec};
use crate::planning::{PlanStats, Planner};
use serde::{Deserialize, Serialize};

/// `P`, `c`, `b` and the held identifications of one learner.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlanningTables {
    spec: RamSpec,
    /// `P(o | s, a)`, `S x A x H`.
    probs: Vec<f64>,
    /// `c_sa`, `S x A`.
    known: Vec<f64>,
    /// `b_sa`, `S x A` (all 0 in `rmax-state`).
    bonus: Vec<f64>,
    /// The type each state was identified as ([`NOT_IDENTIFIED`]: none).
    identified_as: Vec<u32>,
}

impl PlanningTables {
    /// Uniform laws, nothing known, no bonus, nothing identified.
    pub fn new(spec: RamSpec) -> Self {
        let pairs = spec.n_states * spec.n_actions;
        PlanningTables {
            spec,
            probs: vec![1.0 / spec.n_outcomes as f64; pairs * spec.n_outcomes],
            known: vec![0.0; pairs],
            bonus: vec![0.0; pairs],
            identified_as: vec![NOT_IDENTIFIED; spec.n_states],
        }
    }

    /// `c_sa`, `S x A`.
    pub fn known(&self) -> &[f64] {
        &self.known
    }

    /// `P(. | s, a)` into `out`.
    pub fn outcome_probs(&self, s: usize, a: usize, out: &mut [f64]) {
        let i = self.spec.sao(s, a, 0);
        out.copy_from_slice(&self.probs[i..i + self.spec.n_outcomes]);
    }

    /// State `s`'s laws, `A x H`, for the learner to write.
    pub fn laws_mut(&mut self, s: usize) -> &mut [f64] {
        let per_state = self.spec.n_actions * self.spec.n_outcomes;
        &mut self.probs[s * per_state..(s + 1) * per_state]
    }

    /// Judges state `s` from its evidence `e` and most likely type `k_map`: whether it is
    /// identified (with the hysteresis), then `c_sa` and `b_sa` of each of its pairs
    /// ([`ExplorationRule::pair`]; `type_visits[a]` is `N_{k_map a}`; Eq. B3 only when
    /// `probing`). Returns whether `s` has samples and one of its pairs earns a bonus, which
    /// outside the probing phase is an Eq. B1 or B2 bonus. Judging a state twice gives the
    /// same identification.
    pub fn judge_state(
        &mut self,
        rule: &ExplorationRule,
        s: usize,
        (e, k_map): (&TypeEvidence, u32),
        counts: &CountTable,
        type_visits: &[f64],
        probing: bool,
    ) -> bool {
        let identified = rule.identify(e, k_map, &mut self.identified_as[s]);
        let n_s = state_total(counts, s);
        let mut earns = false;
        for (a, &n_ka) in type_visits.iter().enumerate() {
            let sa = s * self.spec.n_actions + a;
            let visits = (n_s, counts.visits(s, a));
            (self.known[sa], self.bonus[sa]) = rule.pair(e, identified, visits, n_ka, probing);
            earns |= self.bonus[sa] > 0.0;
        }
        n_s > 0.0 && earns
    }

    /// Re-plans on the tables with the optimism of `exploration`.
    pub fn replan(&self, exploration: &Exploration, planner: &mut Planner) -> PlanStats {
        planner.replan(&self.probs, exploration.optimism(&self.known, &self.bonus))
    }
}
