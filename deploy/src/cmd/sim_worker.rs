//! `snakectl sim-worker`: a sim worker in the foreground (the `sim` crate's node).

use super::summary::print_json;
use sim::worker::WorkerArgs;

/// Runs the worker until it stops; prints its summary.
pub(super) async fn run(args: WorkerArgs) -> anyhow::Result<()> {
    print_json(&sim::worker::run(args).await?)
}
