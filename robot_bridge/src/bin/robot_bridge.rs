//! `robot-bridge`: the onboard process of the snake robot.

use clap::Parser;
use robot_bridge::cli::BridgeArgs;

/// Drives the snake's valves at 60 Hz on the learner's latest policy and streams every real
/// transition, journaled on disk until acknowledged. E-stop: `snake/<fleet>/v1/cmd/estop/<operator>`,
/// SIGUSR1 (SIGUSR2 releases) or the config's e-stop file.
#[derive(Parser)]
#[command(name = "robot-bridge", version, about)]
struct Cli {
    #[command(flatten)]
    args: BridgeArgs,
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    keyexprs::runtime::init_logging("info");
    robot_bridge::cli::run(Cli::parse().args).await
}
