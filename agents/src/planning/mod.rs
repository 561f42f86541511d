//! Planning on a learned relocation action model.
//!
//! [`Backup`] runs value iteration with the soft Rmax backup
//! `Q = c (R + b + gamma E[V]) + (1 - c) R_max / (1 - gamma)` ([`Optimism`] holds `c` and the
//! bonus `b`) under a stopping rule
//! ([`ValueIteration`]); [`Planner`] is what a learner keeps between updates (the backup
//! tables, the warm-started values and the greedy policy).

mod planner;
mod value_iteration;

pub use planner::{mean_over_actions, normalise_row, Planner};
pub use value_iteration::{Backup, Optimism, PlanStats, ValueIteration};
