//! Shared by the agents test files.

use agents::envs::GridConfig;
use agents::experiment::{run_grid, RunConfig, RunTrace};
use agents::learners::ExplorationMode;
use agents::learners::OutcomeLikelihood;
use agents::learners::{LearnerKind, LearnerParams};
use agents::planning::ValueIteration;

/// A `steps`-sample run of `kind` on the default 3-type grid of `seed` (m = 46, model
/// precision 0.2, policy 0.1, evaluated every 500 steps), SC-Rmax exploring by `exploration`.
pub fn short_run(
    kind: LearnerKind,
    seed: u64,
    steps: usize,
    exploration: ExplorationMode,
) -> RunTrace {
    let cfg = RunConfig {
        steps,
        eval_every: 500,
        epsilon_model: 0.2,
        epsilon_policy: 0.1,
        params: LearnerParams {
            m: 46.0,
            n_types: 3,
            seed,
            exploration,
            likelihood: OutcomeLikelihood::Categorical,
            vi: ValueIteration {
                tolerance: 1e-4,
                max_sweeps: 10_000,
            },
        },
    };
    let grid = GridConfig {
        seed,
        ..GridConfig::default()
    };
    run_grid(kind, grid, &cfg, &|_| {}).unwrap()
}
