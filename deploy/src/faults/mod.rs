//! `snakectl faults`: the fault suite. A local cluster of real processes runs the snake MDP
//! while a seeded schedule injects one fault at a time:
//!
//! ```text
//!   w0, w1 ──────────────────┐
//!   w2 ───────┐               ▼
//!   robot ────┴─▶ proxy ──▶ edge router ──▶ tap router (this process) ◀── learner
//!   bridge "pi"  (cut)      (child, killed)   reference tally             (checkpoint)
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
//!   transition checks; spoofed sources, impersonated workers, `low_water` jumps and
//!   `seq = u64::MAX`, each on a real sender's own key, reach the key and sequence checks),
//!   a run-id flood (empty batches of 32 new runs on each sim worker's key), one
//!   well-formed batch above the 4 MiB message limit, and exact replays of batches already
//!   sent, each on its own key;
//! - **learner_without_checkpoint**: SIGKILL the learner and run one with `--ephemeral`
//!   for 2-4 s (its acks say they are not durable: the bridge must keep its journal, and
//!   what sim workers drop on its acks is not promised), then restart the durable one;
//! - **corrupt_checkpoint**: SIGKILL the learner, overwrite 32 bytes inside its newest
//!   snapshot, restart it: it must resume from the previous generation plus the logs after
//!   it, losing nothing it acknowledged;
//! - **estop_across_restart**: `snakectl estop engage`, SIGKILL the bridge, restart it: it
//!   must report the latch and make no new transition for more than a primitive, until
//!   `snakectl estop release`;
//! - **kill_bridge_in_learner_outage**: SIGKILL the learner, then the bridge; restart the
//!   bridge while the learner is still down, then the learner;
//! - **journal_full**: the learner replaced by an ephemeral one (so nothing leaves the
//!   journal), the bridge restarted with an 8 KiB journal bound and the virtual robot ten
//!   times faster: the bound must stop the robot (its stats count it), and nothing may be
//!   lost once the durable learner is back.
//!
//! Faults come in rounds: each round is every kind once (or those `--kinds` names), in a
//! seeded random order; the suite runs whole rounds until `--duration` has passed.
//!
//! **The reference** shares no code with what it checks. The tap router's own subscribers
//! see every sample routed to the learner. Those from other sessions (the senders'; never
//! the suite's own hostile payloads) feed a minimal `tally::Tally`: each distinct
//! `(worker, run, seq)` once, with its transitions, per sender and per count-table cell.
//! Acks are collected per run by the seqs they cover (`highest_contiguous_seq`): the
//! batches a durable ack is the first to cover are promised, those a non-durable one covers
//! first never are, and what is promised is read from the tally by batch identity
//! (`tap::Promised`). The robot's journal files are read by an
//! independent, read-only reader (`journal_files`), never by the bridge's own
//! `Journal::open`, which repairs what it opens. The learner connects to the tap router
//! only, so whatever reaches the learner has passed the tap: its counts can never exceed
//! the tally's unless something was counted twice. That is why the router that is killed
//! is an *edge* router between the senders and the tap: killing it cuts every sender off at
//! once and throws away the routing state they declared, while nothing can reach the learner
//! behind the tap's back. The tap router itself is never killed, nor is the learner's own
//! link to its router.
//!
//! At the end every sender drains (SIGTERM; the bridge waits up to 10 s for the acks of
//! its whole journal), the learner checkpoints, and the report compares the learner's final
//! checkpoint against the tally, the durable acknowledgements seen on the wire, and the
//! robot's journal:
//!
//! - *acknowledged data lost*: per sender, the transitions of the batches promised to it
//!   (by any learner incarnation) minus its transitions in the final counts, when
//!   positive; must be 0;
//! - *counted twice*: per cell of the sim and of the real count table, and per sender,
//!   final minus tally, when positive (whichever sum is larger); must be 0;
//! - *real transitions lost*: the robot's journaled transitions minus its transitions in the
//!   final counts; must be 0. Journaled: every robot batch the tap saw (the bridge journals
//!   a batch before it publishes it) and every record in the journal files, read after each
//!   SIGKILL of the bridge (before the restart) and after the drain. Reading the files at
//!   each kill keeps the check independent of the restarted bridge (one that skipped or
//!   lost its journal shows up here);
//! - *learner panics*: `panicked` in any learner log, or a failed clean exit; must be 0;
//! - *hostile transitions folded*: transitions of any sender but the suite's in the final
//!   counts; must be 0;
//! - *moves while e-stop latched*: new robot transitions seen from 500 ms after the robot
//!   confirmed the e-stop until the release; must be 0;
//! - *time to recover*, per fault, from its end (restart, restore, last hostile payload) to
//!   the first sign of health: a policy resting on more sim transitions than any before the
//!   kill (the learner faults) or before the flood; an acknowledgement of the restarted
//!   worker's new run (kill_worker); a durable acknowledgement taking a sender beyond what
//!   the tap had seen from it at the restart or restore, i.e. of a transition sent after it:
//!   from the robot (the bridge faults, estop_across_restart after the release,
//!   journal_full after the durable learner's return), from the robot and `w2` (cut), from
//!   every sender (kill_router). The virtual robot runs in real time, one motion primitive
//!   (one transition) about every 2.3 s (a 0.3 s settle, a 2 s hold): a recovery that
//!   waits for a new robot transition takes up to that long; the bound
//!   (`--recover-within`, 20 s) is about nine primitives.
//!
//! Each figure can fail: `tests/integration/faults_can_fail.rs` breaks one guarantee at a
//! time with a test-only fault switch (`dedup_off`, `ack_before_durable`, `journal_delete_on_open`,
//! `estop_latch_ignored`; [`keyexprs::fault_armed!`]) and requires its figure above
//! zero and a FAIL.

mod cluster;
mod flood;
mod journal_files;
mod report;
mod suite;
mod tally;
mod tap;

pub use flood::{target, write_corpus, Hostile, Target, CORPUS_SENDER};
pub use report::{FaultReport, Recovery};
pub use suite::Fault;

use crate::cmd::{open_router, JsonOut};
use crate::relay::Relay;
use anyhow::Context;
use cluster::{Cluster, Nodes, FLEET};
use keyexprs::runtime::free_port;
use keyexprs::runtime::ZenohArgs;
use keyexprs::FleetKeys;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Duration;
use suite::{run_schedule, wait_until, Rig};
use tap::{max_policy, subscribe, Observed};

/// Options of `snakectl faults`.
#[derive(Debug, Clone, clap::Args)]
pub struct FaultArgs {
    /// How long to inject faults (s): rounds are run whole, so at least one round and until
    /// this much time has passed; the drain and the report come after.
    #[arg(long, default_value_t = 60.0)]
    pub duration: f64,
    /// Seed of the fault schedule.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// The fault kinds to inject, comma-separated (each round is every one of them once, in
    /// a seeded random order) [default: every kind]. Kinds: kill_learner, kill_worker,
    /// kill_bridge, kill_bridge_cut, kill_router, cut, flood, learner_without_checkpoint,
    /// corrupt_checkpoint, estop_across_restart, kill_bridge_in_learner_outage, journal_full.
    #[arg(long, value_delimiter = ',', value_parser = Fault::parse)]
    pub kinds: Vec<Fault>,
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

impl FaultArgs {
    /// The kinds of a round: `--kinds`, or every kind.
    pub fn kinds(&self) -> Vec<Fault> {
        if self.kinds.is_empty() {
            Fault::ALL.to_vec()
        } else {
            self.kinds.clone()
        }
    }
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
    let proxy = Relay::start(([127, 0, 0, 1], edge_port).into()).await?;
    let obs = Arc::new(Mutex::new(Observed::default()));
    let _subs = subscribe(&router, &keys, &obs).await?;

    let proxied = format!("tcp/{}", proxy.listen);
    let mut cluster = Cluster::new(dir.clone(), tap, edge_port, proxied)?;
    let within = Duration::from_secs_f64(args.recover_within);
    let mut nodes = Nodes::start(&mut cluster, within).await?;
    wait_until(within * 2, || max_policy(&obs) > 0)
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
