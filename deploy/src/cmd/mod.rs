//! The `snakectl` command line: one file per subcommand, the [`Command`] enum and its
//! dispatch here. `learner`, `sim-worker` and `robot-bridge` run those crates' nodes in the
//! foreground (the same as their own binaries).

mod acl;
mod bench_fleet;
mod dashboard;
mod estop;
mod faults;
mod learner;
mod link_probe;
mod record;
mod relay;
mod render;
mod replay;
mod router;
mod sim_worker;
mod status;
mod summary;
pub(crate) mod top;
mod up;
mod watch;

pub use acl::AclArgs;
pub use bench_fleet::BenchFleetArgs;
pub use dashboard::DashboardArgs;
pub use estop::{EStopArgs, EStopCommand, EStopSummary};
pub use link_probe::LinkProbeArgs;
pub use record::{RecordArgs, RecordSummary};
pub use relay::RelayArgs;
pub(crate) use render::SnakeTruth;
pub use render::{learned_cells, RenderArgs, Rendered};
pub use replay::{ReplayArgs, ReplaySummary};
pub use router::{open_router, RouterArgs};
pub use status::StatusArgs;
pub use summary::JsonOut;
pub use top::{NodeRow, TopArgs};
pub use up::{UpArgs, UpSummary};
pub use watch::WatchArgs;

use ::learner::LearnerArgs;
use clap::{Parser, Subcommand};
use keyexprs::runtime::print_summary;
use sim::worker::WorkerArgs;

/// Run and inspect a snake-rl fleet over Zenoh.
#[derive(Parser)]
#[command(name = "snakectl", version, about)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

impl Cli {
    /// Runs the subcommand.
    pub async fn run(self) -> anyhow::Result<()> {
        self.command.run().await
    }
}

/// A `snakectl` subcommand.
#[derive(Subcommand)]
pub enum Command {
    /// Start a router, the learner and N sim workers on this machine; show progress.
    Up(UpArgs),
    /// Watch something as it changes.
    Watch {
        #[command(subcommand)]
        what: WatchArgs,
    },
    /// List the live nodes of the fleet (from liveliness tokens).
    Status(StatusArgs),
    /// Write the access-controlled router config of a fleet: each node its own user, its
    /// own keys only.
    Acl(AclArgs),
    /// Engage or release a robot's e-stop (latched on the robot until released); waits
    /// for the robot to confirm.
    Estop {
        #[command(subcommand)]
        action: EStopCommand,
    },
    /// Run a Zenoh router (default endpoint tcp/127.0.0.1:7447).
    Router(RouterArgs),
    /// Run the learner in the foreground (the same as the `learner` binary).
    Learner(LearnerArgs),
    /// Run a sim worker in the foreground (the same as the `sim-worker` binary).
    SimWorker(WorkerArgs),
    /// Run a robot bridge in the foreground (the same as the `robot-bridge` binary).
    RobotBridge(::robot_bridge::cli::BridgeArgs),
    /// Show each live node's rates, policy lag, drops, rejects, errors and safety state.
    Top(TopArgs),
    /// Run the fault suite: SIGKILLs, a cut link and hostile floods against a local cluster.
    Faults(crate::faults::FaultArgs),
    /// Record every transition batch, policy and stats message of a fleet to an MCAP file.
    Record(RecordArgs),
    /// Feed an MCAP recording into a learner (directly, or by publishing it).
    Replay(ReplayArgs),
    /// Draw a live learner's learned type map beside the true terrain map (SVG + CSV).
    Render(RenderArgs),
    /// Relay TCP to another address with a shaped link: delay, jitter and stalls (for
    /// testing a fleet across hosts).
    Relay(RelayArgs),
    /// Raw Zenoh over a link, no learner: put stamped payloads, or count them and their
    /// one-way delay (what a link carries, to compare a fleet against).
    LinkProbe {
        #[command(subcommand)]
        end: LinkProbeArgs,
    },
    /// Measure a fleet across a shaped link against the link itself: policy propagation
    /// against raw Zenoh's delay, ingest against raw Zenoh's throughput (needs root: it
    /// makes network namespaces).
    BenchFleet(BenchFleetArgs),
    /// Serve a live view of the fleet in the browser: nodes, policy, learning curve, the
    /// type map and the robot's pose (server-sent events; loopback by default).
    Dashboard(DashboardArgs),
}

impl Command {
    /// Runs it to the end.
    pub async fn run(self) -> anyhow::Result<()> {
        match self {
            Command::Up(args) => up::run(args).await.map(drop),
            Command::Watch { what } => watch::run(&what).await,
            Command::Status(args) => status::run(&args).await,
            Command::Acl(args) => acl::run(&args),
            Command::Estop { action } => estop::run(&action).await,
            Command::Router(args) => router::run(&args).await,
            Command::Learner(args) => learner::run(args).await,
            Command::SimWorker(args) => sim_worker::run(args).await,
            Command::RobotBridge(args) => ::robot_bridge::cli::run(args).await,
            Command::Faults(args) => faults::run(&args).await,
            Command::Top(args) => top::run(&args).await,
            Command::Record(args) => Ok(print_summary(&record::run(&args).await?)?),
            Command::Replay(args) => Ok(print_summary(&replay::run(&args).await?)?),
            Command::Render(args) => render::run(&args).await.map(drop),
            Command::Relay(args) => relay::run(&args).await,
            Command::LinkProbe { end } => link_probe::run(&end).await,
            Command::BenchFleet(args) => bench_fleet::run(&args).await,
            Command::Dashboard(args) => dashboard::run(&args).await,
        }
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_cli_is_consistent() {
        use clap::CommandFactory;
        super::Cli::command().debug_assert();
    }
}
