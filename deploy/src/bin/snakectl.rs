//! `snakectl`: run and inspect a snake-rl fleet.

use clap::{Parser, Subcommand};
use deploy::up::UpArgs;
use keyexprs::runtime::ZenohArgs;
use learner::LearnerArgs;
use sim::worker::WorkerArgs;
use std::time::Duration;

/// Run and inspect a snake-rl fleet over Zenoh.
#[derive(Parser)]
#[command(name = "snakectl", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Start a router, the learner and N sim workers on this machine; show progress.
    Up(UpArgs),
    /// Watch something as it changes.
    Watch {
        #[command(subcommand)]
        what: Watch,
    },
    /// List the live nodes of the fleet (from liveliness tokens).
    Status {
        #[command(flatten)]
        zenoh: ZenohArgs,
        /// How long to collect answers (ms).
        #[arg(long, default_value_t = 1000)]
        timeout_ms: u64,
    },
    /// Run a Zenoh router (default endpoint tcp/127.0.0.1:7447).
    Router {
        #[command(flatten)]
        zenoh: ZenohArgs,
    },
    /// Run the learner in the foreground (the same as the `learner` binary).
    Learner(LearnerArgs),
    /// Run a sim worker in the foreground (the same as the `sim-worker` binary).
    SimWorker(WorkerArgs),
    /// Run a robot bridge in the foreground (the same as the `robot-bridge` binary).
    RobotBridge(robot_bridge::cli::BridgeArgs),
    /// Show each live node's rates, policy lag, drops, rejects, errors and safety state.
    Top(deploy::top::TopArgs),
    /// Run the fault suite: SIGKILLs, a cut link and hostile floods against a local cluster.
    Faults(deploy::faults::FaultArgs),
    /// Record every transition batch and policy of a fleet to a .snakelog file.
    Record(deploy::record::RecordArgs),
    /// Feed a .snakelog recording into a learner (directly, or by publishing it).
    Replay(deploy::replay::ReplayArgs),
    /// Draw a live learner's learned type map beside the true terrain map (SVG + CSV).
    Render(deploy::render::RenderArgs),
}

#[derive(Subcommand)]
enum Watch {
    /// Print each policy version as it arrives.
    Policy {
        #[command(flatten)]
        zenoh: ZenohArgs,
        /// Exit after this many versions.
        #[arg(long)]
        count: Option<u64>,
        /// One JSON object per line.
        #[arg(long)]
        json: bool,
    },
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    keyexprs::runtime::init_logging("warn");
    match Cli::parse().command {
        Command::Up(args) => deploy::up::run(args).await.map(drop),
        Command::Watch {
            what: Watch::Policy { zenoh, count, json },
        } => deploy::watch::run(&zenoh, count, json).await,
        Command::Status { zenoh, timeout_ms } => {
            deploy::status::run(&zenoh, Duration::from_millis(timeout_ms)).await
        }
        Command::Router { zenoh } => deploy::router::run(&zenoh).await,
        Command::Learner(args) => {
            let s = learner::run(args).await?;
            println!("{}", serde_json::to_string(&s)?);
            Ok(())
        }
        Command::SimWorker(args) => {
            let s = sim::worker::run(args).await?;
            println!("{}", serde_json::to_string(&s)?);
            Ok(())
        }
        Command::RobotBridge(args) => print_json(&robot_bridge::cli::run(args).await?),
        Command::Faults(args) => {
            let report = deploy::faults::run(&args).await?;
            anyhow::ensure!(report.pass, "the fault suite failed");
            Ok(())
        }
        Command::Top(args) => deploy::top::run(&args).await,
        Command::Record(args) => print_json(&deploy::record::run(&args).await?),
        Command::Replay(args) => print_json(&deploy::replay::run(&args).await?),
        Command::Render(args) => deploy::render::run(&args).await.map(drop),
    }
}

/// Prints a command's summary as one JSON line on stdout.
fn print_json(summary: &impl serde::Serialize) -> anyhow::Result<()> {
    println!("{}", serde_json::to_string(summary)?);
    Ok(())
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_cli_is_consistent() {
        use clap::CommandFactory;
        super::Cli::command().debug_assert();
    }
}
