//! SC-Rmax's exploration on the paper's grid: the model-bonus backup against the paper's
//! fictitious R_max state (issue 12).

mod common;

use agents::learners::{ExplorationMode, LearnerKind};
use common::short_run;

#[test]
fn exploring_on_the_model_reaches_model_precision_and_the_policy_sooner() {
    // fig3 --seeds 20 (measured every 50 samples): model-bonus reaches model precision in
    // 1,100-2,000 samples on every seed, and the policy in 2,150-3,250 on every seed but
    // seed 10 (8,600; docs/exploration_log.md, Eq. S); rmax-state, which has no neighbour
    // coupling, needs 3,800-4,000 samples on seeds 0, 2 and 3 and 17,600 on seed 1 for
    // model precision.
    // Measured every 500 samples here, so 3,000 and 5,000 leave a margin of a measure or two.
    // The runs are long because the policy must stay settled: without the identification
    // budget, states that lose their identification late call the agent away from the goal
    // again (in fig3 --seeds 20 seed 0 then settles only after 65,800 samples; here seed 2
    // settles at 8,000).
    let model_bonus: Vec<_> = (0..4)
        .map(|seed| {
            short_run(
                LearnerKind::ScRmax,
                seed,
                20_000,
                ExplorationMode::ModelBonus,
            )
        })
        .collect();
    for (seed, t) in model_bonus.iter().enumerate() {
        let precision = t.samples_to_model_precision;
        assert!(
            precision.is_some_and(|n| n <= 3000),
            "seed {seed}: {precision:?}"
        );
        let policy = t.samples_to_policy;
        assert!(
            policy.is_some_and(|n| n <= 5000),
            "seed {seed}: policy {policy:?}"
        );
    }
    let paper_reached = (0..4)
        .filter(|&seed| {
            short_run(LearnerKind::ScRmax, seed, 3000, ExplorationMode::RmaxState)
                .samples_to_model_precision
                .is_some()
        })
        .count();
    assert_eq!(paper_reached, 0);
}
