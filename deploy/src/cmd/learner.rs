//! `snakectl learner`: the learner in the foreground (the `learner` crate's node).

use super::summary::print_json;
use learner::LearnerArgs;

/// Runs the learner until it stops; prints its summary.
pub(super) async fn run(args: LearnerArgs) -> anyhow::Result<()> {
    print_json(&learner::run(args).await?)
}
