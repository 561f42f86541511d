//! `sim-worker`: runs environments on the learner's latest policy and streams transitions.

use clap::Parser;
use sim::worker::{run, WorkerArgs};

/// Runs M simulated environments and sends their transitions to the learner over Zenoh.
#[derive(Parser)]
#[command(name = "sim-worker", version, about)]
struct Cli {
    #[command(flatten)]
    worker: WorkerArgs,
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    keyexprs::runtime::init_logging("info");
    Ok(keyexprs::runtime::print_summary(
        &run(Cli::parse().worker).await?,
    )?)
}
