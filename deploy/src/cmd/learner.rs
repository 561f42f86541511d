//! `snakectl learner`: the learner in the foreground (the `learner` crate's node).

use keyexprs::runtime::print_summary;
use learner::LearnerArgs;

/// Runs the learner until it stops; prints its summary.
pub(super) async fn run(args: LearnerArgs) -> anyhow::Result<()> {
    Ok(print_summary(&learner::run(args).await?)?)
}
