//! `snakectl robot-bridge`: a robot bridge in the foreground (the `robot_bridge` crate's node).

use keyexprs::runtime::print_summary;
use robot_bridge::cli::BridgeArgs;

/// Runs the bridge until it stops; prints its summary.
pub(super) async fn run(args: BridgeArgs) -> anyhow::Result<()> {
    Ok(print_summary(&robot_bridge::cli::run(args).await?)?)
}
