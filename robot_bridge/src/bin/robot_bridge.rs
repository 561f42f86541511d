//! `robot-bridge`: the onboard process of the snake robot.

use clap::Parser;
use keyexprs::ZenohArgs;
use robot_bridge::{wait_for_stop, Bridge, BridgeConfig};
use std::path::PathBuf;
use std::time::Duration;

/// Drives the snake's valves at 60 Hz on the learner's latest policy and streams every real
/// transition, journaled on disk until acknowledged. E-stop: `snake/<fleet>/v1/cmd/estop`,
/// SIGUSR1 (SIGUSR2 releases) or the config's e-stop file.
#[derive(Parser)]
#[command(name = "robot-bridge", version, about)]
struct Cli {
    /// Zenoh connection.
    #[command(flatten)]
    zenoh: ZenohArgs,
    /// Bridge config (JSON; see deploy/pi/bridge.json) [default: a virtual robot].
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Override the config's robot id.
    #[arg(long)]
    id: Option<String>,
    /// Override the config's journal directory.
    #[arg(long, value_name = "DIR")]
    journal_dir: Option<PathBuf>,
    /// Override the config's sim config (the MDP; must be the learner's).
    #[arg(long, value_name = "FILE")]
    sim_config: Option<PathBuf>,
    /// On shutdown, wait this long (ms) for the learner to acknowledge the journal.
    #[arg(long, default_value_t = 3000)]
    drain_ms: u64,
    /// Stop after this many seconds [default: run until SIGINT/SIGTERM].
    #[arg(long)]
    duration: Option<f64>,
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    keyexprs::logging::init("info");
    let cli = Cli::parse();
    let mut cfg = match &cli.config {
        Some(p) => BridgeConfig::load(p)?,
        None => BridgeConfig::default(),
    };
    if let Some(id) = cli.id {
        cfg.id = id;
    }
    if let Some(d) = cli.journal_dir {
        cfg.journal.dir = d;
    }
    if let Some(s) = cli.sim_config {
        cfg.sim_config = Some(s);
    }
    let bridge = Bridge::start(cfg, &cli.zenoh, Duration::from_millis(cli.drain_ms)).await?;
    wait_for_stop(cli.duration).await;
    let summary = bridge.shutdown().await?;
    println!("{}", serde_json::to_string(&summary)?);
    Ok(())
}
