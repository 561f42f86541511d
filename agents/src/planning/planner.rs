//! What every learner keeps for planning: the backup tables, the stopping rule, and the
//! warm-started values and greedy policy of the last update.

use super::value_iteration::{Backup, Optimism, PlanStats, ValueIteration};
use crate::model::ActionId;
use crate::model::EnvSpec;
use serde::{Deserialize, Serialize};

/// The planning half of a learner.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Planner {
    /// The environment's backup tables.
    pub backup: Backup,
    /// The stopping rule.
    pub vi: ValueIteration,
    /// `V` of the last update; the warm start of the next.
    pub values: Vec<f64>,
    /// The greedy policy of the last update.
    pub policy: Vec<ActionId>,
}

impl Planner {
    /// Fresh planning state: every value starts at the optimistic `R_max / (1 - gamma)`.
    pub fn new(env: &EnvSpec, vi: ValueIteration) -> Self {
        let backup = Backup::new(&env.ram, &env.task);
        let n = env.ram.spec().n_states;
        let values = vec![backup.optimistic_value(); n];
        Planner {
            backup,
            vi,
            values,
            policy: vec![0; n],
        }
    }

    /// Re-plans on `probs` (`S x A x H`) with `optimism` (Eq. Q), warm-started from the
    /// last values: the planning half of a learner's update.
    pub fn replan(&mut self, probs: &[f64], optimism: Optimism<'_>) -> PlanStats {
        self.backup.solve(
            &self.vi,
            probs,
            optimism,
            &mut self.values,
            &mut self.policy,
        )
    }
}

/// Per-state known-ness from an `S x A` table: the mean over actions.
pub fn mean_over_actions(known: &[f64], n_actions: usize) -> Vec<f64> {
    known
        .chunks(n_actions)
        .map(|row| row.iter().sum::<f64>() / n_actions as f64)
        .collect()
}

/// Normalises an outcome-count row into `out`; a row without data becomes uniform.
pub fn normalise_row(row: &[f64], out: &mut [f64]) {
    let n: f64 = row.iter().sum();
    if n > 0.0 {
        for (o, &c) in out.iter_mut().zip(row) {
            *o = c / n;
        }
    } else {
        out.fill(1.0 / out.len() as f64);
    }
}
