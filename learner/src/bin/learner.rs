//! `learner`: folds every worker's transitions into one model and publishes its policy.

use clap::Parser;
use learner::{run, LearnerArgs};

/// Ingests transitions over Zenoh, runs SC-Rmax (or Rmax, or the oracle), publishes
/// versioned policies, answers policy/latest, checkpoints and resumes.
#[derive(Parser)]
#[command(name = "learner", version, about)]
struct Cli {
    #[command(flatten)]
    learner: LearnerArgs,
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    keyexprs::runtime::init_logging("info");
    Ok(keyexprs::runtime::print_summary(
        &run(Cli::parse().learner).await?,
    )?)
}
