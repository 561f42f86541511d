//! `snakectl estop engage|release --robot R`: sends an e-stop on `cmd/estop/<by>` (express, at
//! real-time priority, blocking on congestion) and re-sends it until the robot's own stats
//! report it, so a command that reached no robot fails instead of passing silently. The
//! robot latches an engaged e-stop across its restarts (`robot_bridge::latch`); only a
//! release clears it. The access-control list lets each operator put only on its own `cmd/estop/<id>`: the
//! key says who released, whatever the message claims.

use keyexprs::runtime::{print_summary, wait_for_stop, ZenohArgs};
use keyexprs::{
    check_segment, from_json, to_json, BridgeStats, EStop, FleetKeys, Role, SafetyState,
};
use serde::Serialize;
use std::time::{Duration, Instant};
use zenoh::qos::{CongestionControl, Priority};

/// Engage or release.
#[derive(Debug, Clone, clap::Subcommand)]
pub enum EStopCommand {
    /// Vent the robot now and latch the e-stop until it is released.
    Engage(EStopArgs),
    /// Release a robot's e-stop (its latch included): it may move again.
    Release(EStopArgs),
}

/// Options of `snakectl estop engage|release`.
#[derive(Debug, Clone, clap::Args)]
pub struct EStopArgs {
    /// Zenoh connection (as an operator: only operators may put the e-stop).
    #[command(flatten)]
    pub zenoh: ZenohArgs,
    /// The robot.
    #[arg(long)]
    pub robot: String,
    /// Who sends it: your operator id. It is the key the e-stop goes on
    /// (`cmd/estop/<by>`), which the ACL lets only that operator put on, and what the
    /// robot's log and latch record [default: $USER, else `operator`].
    #[arg(long)]
    pub by: Option<String>,
    /// Why, for the robot's log and latch.
    #[arg(long, default_value = "")]
    pub reason: String,
    /// Give up after this many seconds without the robot reporting the new state.
    #[arg(long, default_value_t = 10.0)]
    pub wait_s: f64,
    /// Engage only: once confirmed, go on re-asserting every 500 ms until SIGINT/SIGTERM.
    #[arg(long)]
    pub hold: bool,
}

/// What `snakectl estop` prints when the robot confirmed.
#[derive(Debug, Clone, Serialize)]
pub struct EStopSummary {
    /// `"summary"`.
    pub event: &'static str,
    /// Engaged (`true`) or released.
    pub engage: bool,
    /// The robot.
    pub robot: String,
    /// The safety state the robot reported.
    pub state: SafetyState,
    /// Seconds from the first send to the robot's report.
    pub confirmed_after_s: f64,
    /// Messages sent until then.
    pub sent: u64,
}

/// How often the message is re-sent while waiting, and while holding.
const RESEND: Duration = Duration::from_millis(250);

/// Sends the e-stop until the robot confirms; holds it if asked.
pub(super) async fn run(cmd: &EStopCommand) -> anyhow::Result<()> {
    let (args, engage) = match cmd {
        EStopCommand::Engage(a) => (a, true),
        EStopCommand::Release(a) => (a, false),
    };
    check_segment("robot id", &args.robot)?;
    let by = args
        .by
        .clone()
        .or_else(|| std::env::var("USER").ok())
        .unwrap_or_else(|| "operator".into());
    let keys = FleetKeys::new(&args.zenoh.fleet)?;
    let key = keys.estop(&by)?;
    let msg = to_json(&EStop {
        robot: Some(args.robot.clone()),
        ..EStop::command(engage, &by, &args.reason)
    })?;
    let session = args.zenoh.open().await.map_err(anyhow::Error::from_boxed)?;
    let publisher = session
        .declare_publisher(key)
        .congestion_control(CongestionControl::Block)
        .priority(Priority::RealTime)
        .express(true)
        .await
        .map_err(anyhow::Error::from_boxed)?;
    let stats = session
        .declare_subscriber(keys.stats(Role::Robot, &args.robot)?)
        .await
        .map_err(anyhow::Error::from_boxed)?;
    let (started, mut sent) = (Instant::now(), 0u64);
    let deadline = started + Duration::from_secs_f64(args.wait_s.max(0.0));
    let state = loop {
        publisher
            .put(msg.clone())
            .await
            .map_err(anyhow::Error::from_boxed)?;
        sent += 1;
        let until = (Instant::now() + RESEND).min(deadline);
        if let Some(state) = confirmed(&stats, engage, until).await {
            break state;
        }
        anyhow::ensure!(
            Instant::now() < deadline,
            "robot {:?} did not report the e-stop {} within {} s (is it running and \
             connected, and is this session an operator's?)",
            args.robot,
            if engage { "engaged" } else { "released" },
            args.wait_s
        );
    };
    print_summary(&EStopSummary {
        event: "summary",
        engage,
        robot: args.robot.clone(),
        state,
        confirmed_after_s: started.elapsed().as_secs_f64(),
        sent,
    })?;
    if engage && args.hold {
        let hold = wait_for_stop(None);
        tokio::pin!(hold);
        let mut every = tokio::time::interval(Duration::from_millis(500));
        loop {
            tokio::select! {
                _ = &mut hold => break,
                _ = every.tick() => {
                    publisher.put(msg.clone()).await.map_err(anyhow::Error::from_boxed)?;
                }
            }
        }
    }
    session.close().await.map_err(anyhow::Error::from_boxed)
}

/// Reads the robot's stats until `until`; returns its state once it is an e-stop state
/// (`engage`) or not one (a release).
async fn confirmed(
    stats: &zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
    engage: bool,
    until: Instant,
) -> Option<SafetyState> {
    while let Ok(Ok(sample)) = tokio::time::timeout(
        until.saturating_duration_since(Instant::now()),
        stats.recv_async(),
    )
    .await
    {
        if let Ok(s) = from_json::<BridgeStats>(&sample.payload().to_bytes()) {
            if s.safety.is_estop() == engage {
                return Some(s.safety);
            }
        }
    }
    None
}
