//! `snakectl sim-worker`: a sim worker in the foreground (the `sim` crate's node).

use keyexprs::runtime::print_summary;
use sim::worker::WorkerArgs;

/// Runs the worker until it stops; prints its summary.
pub(super) async fn run(args: WorkerArgs) -> anyhow::Result<()> {
    Ok(print_summary(&sim::worker::run(args).await?)?)
}
