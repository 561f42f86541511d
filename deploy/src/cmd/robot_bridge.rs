//! `snakectl robot-bridge`: a robot bridge in the foreground (the `robot_bridge` crate's node).

use super::summary::print_json;
use robot_bridge::cli::BridgeArgs;

/// Runs the bridge until it stops; prints its summary.
pub(super) async fn run(args: BridgeArgs) -> anyhow::Result<()> {
    print_json(&robot_bridge::cli::run(args).await?)
}
