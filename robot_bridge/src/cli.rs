//! The `robot-bridge` command line, shared by the `robot-bridge` binary and
//! `snakectl robot-bridge`: a config file with per-flag overrides, run until a stop signal.

use crate::hardware::Backend;
use crate::{Bridge, BridgeConfig};
use keyexprs::runtime::print_summary;
use keyexprs::runtime::ZenohArgs;
use std::path::PathBuf;
use std::time::Duration;

/// Drives the snake's valves at 60 Hz on the learner's latest policy and streams every real
/// transition, journaled on disk until acknowledged. E-stop: `snake/<fleet>/v1/cmd/estop/<operator>`,
/// SIGUSR1 (SIGUSR2 releases) or the config's e-stop file.
#[derive(Debug, Clone, clap::Args)]
pub struct BridgeArgs {
    /// Zenoh connection.
    #[command(flatten)]
    pub zenoh: ZenohArgs,
    /// Bridge config (JSON; see deploy/pi/bridge.json) [default: a virtual robot].
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Override the config's robot id.
    #[arg(long)]
    pub id: Option<String>,
    /// Override the config's journal directory.
    #[arg(long, value_name = "DIR")]
    pub journal_dir: Option<PathBuf>,
    /// Override the config's sim config (the MDP; must be the learner's).
    #[arg(long, value_name = "FILE")]
    pub sim_config: Option<PathBuf>,
    /// On shutdown, wait this long (ms) for the learner to acknowledge the journal.
    #[arg(long, default_value_t = 3000)]
    pub drain_ms: u64,
    /// Stop after this many seconds [default: run until SIGINT/SIGTERM].
    #[arg(long)]
    pub duration: Option<f64>,
    /// Only claim the valves, close them and exit (the unit's `ExecStopPost=`: whatever
    /// ended the bridge, the valves end closed). Reads the config's hardware section alone.
    #[arg(long)]
    pub vent: bool,
}

impl BridgeArgs {
    /// The config file (or the default virtual robot) with the flags' overrides applied.
    pub fn bridge_config(&self) -> anyhow::Result<BridgeConfig> {
        let mut cfg = match &self.config {
            Some(p) => BridgeConfig::load(p)?,
            None => BridgeConfig::default(),
        };
        if let Some(id) = &self.id {
            cfg.id = id.clone();
        }
        if let Some(d) = &self.journal_dir {
            cfg.journal.dir = d.clone();
        }
        if let Some(s) = &self.sim_config {
            cfg.sim_config = Some(s.clone());
        }
        Ok(cfg)
    }
}

/// Runs the bridge until SIGINT, SIGTERM or `--duration`, drains it, and prints its summary
/// (one JSON line); an error if a bridge thread ended first ([`Bridge::run`]). With
/// `--vent`, only vents the valves.
pub async fn run(args: BridgeArgs) -> anyhow::Result<()> {
    let cfg = args.bridge_config()?;
    if args.vent {
        drop(Backend::claim(&cfg)?);
        tracing::info!("valves vented");
        return Ok(());
    }
    let bridge = Bridge::start(cfg, &args.zenoh, Duration::from_millis(args.drain_ms)).await?;
    Ok(print_summary(&bridge.run(args.duration).await?)?)
}
