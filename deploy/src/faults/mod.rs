//! `snakectl faults`: the fault suite. A local cluster of real processes runs the snake MDP
//! while a seeded schedule injects one fault at a time:
//!
//! ```text
//!   w0, w1 ──────────────────┐
//!   w2 ───────┐               ▼
//!   robot ────┴─▶ proxy ──▶ edge router ──▶ tap router (this process) ◀── learner
//!   bridge "pi"  (cut)      (child, killed)   reference Ingestor          (checkpoint)
//! ```
//!
//! - **kill_learner**, **kill_worker**, **kill_bridge**, **kill_router**: SIGKILL the
//!   learner, a sim worker (`w0`..`w2`), the robot bridge (the virtual robot, its journal in
//!   `<dir>/pi-journal`) or the edge router at a random time; restart it after a pause
//!   (the learner from its checkpoint, the bridge on the same journal);
//! - **kill_bridge_cut**: cut the bridge off for 2.5-4 s (longer than a motion primitive),
//!   SIGKILL it, restore the link, restart it: the transitions it made while cut off exist
//!   only in its journal, and the new process must deliver them (one fault at a time would
//!   otherwise never leave the journal anything the learner lacks);
//! - **cut**: the proxy cuts the robot bridge and `w2` off from the learner for 1-4 s (`w2`
//!   stays behind the proxy with the robot: the cut then tests both resend paths, the
//!   sim worker's in-memory outbox and the robot's journal, and recovery waits for both);
//! - **flood**: a burst of hostile payloads ([`Hostile`], built against the suite's
//!   snake MDP, so out-of-range and NaN batches pass the env-hash check and reach the
//!   transition checks; spoofed sources, impersonated workers and impossible sequence
//!   numbers, each on a real sender's own key, reach the key and sequence checks) and
//!   exact replays of batches already sent, each on its own key.
//!
//! Faults come in rounds: each round is every kind once, in a seeded random order.
//!
//! **The tap.** The tap router's own subscriber feeds a *reference* [`learner::Ingestor`] with every
//! payload routed: the learner that never crashes. The learner connects to the tap router
//! only, so whatever reaches the learner has passed the tap: its counts can never exceed the
//! reference's unless something was counted twice. That is why the router that is killed is
//! an *edge* router between the senders and the tap: killing it cuts every sender off at
//! once and throws away the routing state they declared, while nothing can reach the learner
//! behind the tap's back. The tap router itself is never killed (it is the reference; a
//! learner and a tap reconnecting to a restarted router in some order could each miss
//! batches the other folded, and the counted-twice check would no longer be sound), nor is
//! the learner's own link to its router.
//!
//! At the end every sender drains (SIGTERM; the bridge waits up to 10 s for the acks of
//! its whole journal), the learner checkpoints, and the report compares the learner's final
//! checkpoint against the reference, every acknowledgement seen on the wire, and the
//! robot's journal:
//!
//! - *acknowledged data lost*: per sender (sim workers and the robot), transitions
//!   acknowledged (by any learner incarnation) minus transitions in the final counts, when
//!   positive; must be 0;
//! - *counted twice*: per cell of the sim and of the real count table, final minus
//!   reference, when positive (every transition adds one to one cell); must be 0;
//! - *real transitions lost*: the robot's journaled transitions minus its transitions in the
//!   final counts; must be 0. Journaled: every robot batch the tap saw (the bridge journals
//!   a batch before it publishes it) and every record in the journal files, read with
//!   [`robot_bridge::journal::Journal`] after each SIGKILL of the bridge (before the restart) and after the drain.
//!   An acknowledged record may be deleted, but only once the learner, behind the tap, had
//!   it; and reading the files at each kill keeps the check independent of the restarted
//!   bridge (one that skipped or lost its journal shows up here);
//! - *learner panics*: `panicked` in any learner log, or a failed clean exit; must be 0;
//! - *hostile transitions folded*: transitions of any sender but the suite's in the final
//!   counts; must be 0;
//! - *time to recover*, per fault, from its end (restart, restore, last hostile payload) to
//!   the first sign of health: a policy resting on more sim transitions than the tap had
//!   seen at the restart (kill_learner) or than any policy before (flood); an
//!   acknowledgement of the restarted worker's new run (kill_worker); an acknowledgement
//!   taking a sender beyond what the tap had seen from it at the restart or restore, i.e. of
//!   a transition sent after it: from the robot (kill_bridge, kill_bridge_cut: a new
//!   transition or a journal record that never got out), from the robot and `w2` (cut),
//!   from every sender (kill_router). The virtual robot runs in real time, one motion
//!   primitive (one transition) about every 2 s: a recovery that waits for a new robot
//!   transition takes up to that long (after a cut or a router kill the journal's resend
//!   of what the robot did meanwhile usually comes first); the bound (`--recover-within`,
//!   20 s) is ten primitives.

mod cluster;
mod flood;
mod proxy;
mod report;
mod suite;
mod tap;

pub use flood::{target, write_corpus, Hostile, Target, CORPUS_SENDER};
pub use report::{FaultReport, Recovery};
pub use suite::Fault;

use crate::cmd::{open_router, JsonOut};
use anyhow::Context;
use cluster::{Cluster, Nodes, FLEET};
use keyexprs::runtime::free_port;
use keyexprs::runtime::ZenohArgs;
use keyexprs::FleetKeys;
use proxy::Proxy;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Duration;
use suite::{run_schedule, wait_until, Rig};
use tap::{obs_now, subscribe, Observed};

/// Options of `snakectl faults`.
#[derive(Debug, Clone, clap::Args)]
pub struct FaultArgs {
    /// How long to inject faults (s); the drain and the report come after.
    #[arg(long, default_value_t = 60.0)]
    pub duration: f64,
    /// Seed of the fault schedule.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Hostile payloads per flood burst.
    #[arg(long, default_value_t = 200)]
    pub flood: usize,
    /// A fault that shows no recovery within this long (s) is reported unrecovered.
    #[arg(long, default_value_t = 20.0)]
    pub recover_within: f64,
    /// Where the nodes' logs, the checkpoint and the robot's journal go [default: a new
    /// temp directory].
    #[arg(long, value_name = "DIR")]
    pub dir: Option<PathBuf>,
    /// `--json FILE`: also write the report there.
    #[command(flatten)]
    pub json: JsonOut,
    /// Instead of running: write the hostile-payload corpus (three of each kind but the
    /// oversize one, against this suite's fleet and environment) to this directory.
    #[arg(long, value_name = "DIR")]
    pub write_corpus: Option<PathBuf>,
}

/// Runs the suite and returns its report.
pub async fn run(args: &FaultArgs) -> anyhow::Result<FaultReport> {
    if let Some(dir) = &args.write_corpus {
        let n = write_corpus(dir, args.seed)?;
        println!("wrote {n} hostile payloads to {}", dir.display());
        return Ok(FaultReport {
            pass: true,
            ..FaultReport::default()
        });
    }
    let dir = match &args.dir {
        Some(d) => d.clone(),
        None => std::env::temp_dir().join(format!("snake-faults-{}", std::process::id())),
    };
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir)?;
    let keys = FleetKeys::new(FLEET)?;
    let target = target()?;
    let tap = format!("tcp/127.0.0.1:{}", free_port()?);
    let router = open_router(
        &ZenohArgs {
            fleet: FLEET.into(),
            listen: vec![tap.clone()],
            ..ZenohArgs::default()
        },
        false,
    )
    .await?;
    let edge_port = free_port()?;
    let proxy = Proxy::start(([127, 0, 0, 1], edge_port).into()).await?;
    let obs = Arc::new(Mutex::new(Observed::new(&target)));
    let _subs = subscribe(&router, &keys, &obs).await?;

    let proxied = format!("tcp/{}", proxy.listen);
    let mut cluster = Cluster::new(dir.clone(), tap, edge_port, proxied)?;
    let within = Duration::from_secs_f64(args.recover_within);
    let mut nodes = Nodes::start(&mut cluster, within).await?;
    wait_until(within * 2, || obs_now(&obs).max_policy_transitions > 0)
        .await
        .context("the cluster never published a policy")?;

    let mut report = FaultReport {
        seed: args.seed,
        ..FaultReport::default()
    };
    let rig = Rig {
        cluster: &mut cluster,
        nodes: &mut nodes,
        proxy: &proxy,
        obs: &obs,
        router: &router,
        keys: &keys,
        target: &target,
    };
    run_schedule(rig, args, within, &mut report).await?;

    proxy.restore();
    let clean = nodes.drain().await;
    report.finish(&cluster, &nodes, &obs, clean)?;
    router.close().await.map_err(anyhow::Error::from_boxed)?;
    args.json.write(&report)?;
    report::print_report(&report, &dir);
    Ok(report)
}
