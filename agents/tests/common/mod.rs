//! Shared by the agents test files.

use agents::envs::GridConfig;
use agents::experiment::{run_grid, RunConfig, RunTrace};
use agents::learners::ExplorationMode;
use agents::learners::OutcomeLikelihood;
use agents::learners::{LearnerKind, LearnerParams};
use agents::planning::ValueIteration;

/// The parameters of the agents tests' grid runs: m = 46 (fig3's), told K = 3, `auto`
/// probing, SC-Rmax exploring by `exploration`.
pub fn grid_params(seed: u64, exploration: ExplorationMode) -> LearnerParams {
    LearnerParams {
        m: 46.0,
        n_types: 3,
        seed,
        exploration,
        likelihood: OutcomeLikelihood::Categorical,
        probe: true,
        vi: ValueIteration {
            tolerance: 1e-4,
            max_sweeps: 10_000,
        },
    }
}

/// A `steps`-sample run of `kind` with `params` on `grid` (model precision 0.2, policy 0.1,
/// evaluated every 500 steps).
pub fn grid_run(
    kind: LearnerKind,
    grid: GridConfig,
    steps: usize,
    params: LearnerParams,
) -> RunTrace {
    let cfg = RunConfig {
        steps,
        eval_every: 500,
        epsilon_model: 0.2,
        epsilon_policy: 0.1,
        params,
    };
    run_grid(kind, grid, &cfg, &|_| {}).unwrap()
}

/// A `steps`-sample run of `kind` on the default 3-type grid of `seed` ([`grid_params`]).
pub fn short_run(
    kind: LearnerKind,
    seed: u64,
    steps: usize,
    exploration: ExplorationMode,
) -> RunTrace {
    let grid = GridConfig {
        seed,
        ..GridConfig::default()
    };
    grid_run(kind, grid, steps, grid_params(seed, exploration))
}
