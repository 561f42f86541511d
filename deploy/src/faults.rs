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
//! - **flood**: a burst of hostile payloads ([`crate::flood`], built against the suite's
//!   snake MDP, so out-of-range and NaN batches pass the env-hash check and reach the
//!   transition checks) and exact replays of batches already sent, on the sim and real
//!   transition keys.
//!
//! Faults come in rounds: each round is every kind once, in a seeded random order.
//!
//! **The tap.** The tap router's own subscriber feeds a *reference* [`Ingestor`] with every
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
//!   [`Journal`] after each SIGKILL of the bridge (before the restart) and after the drain.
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

use crate::children::{free_port, ChildProc};
use crate::flood::{Hostile, Target};
use crate::proxy::Proxy;
use crate::router::open_router;
use anyhow::Context;
use keyexprs::{Ack, FleetKeys, Policy, Source, TransitionBatch, decode};
use keyexprs::runtime::ZenohArgs;
use learner::{Checkpoint, IngestConfig, IngestOutcome, Ingestor};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use robot_bridge::config::JournalConfig;
use robot_bridge::journal::Journal;
use serde::Serialize;
use agents::envs::{EnvArgs, EnvKind};
use std::collections::{BTreeMap, HashMap, HashSet, VecDeque};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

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
    /// Also write the report as JSON here.
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
    /// Instead of running: write the hostile-payload corpus (three of each kind but the
    /// oversize one, against this suite's fleet and environment) to this directory.
    #[arg(long, value_name = "DIR")]
    pub write_corpus: Option<PathBuf>,
}

/// The suite's environment: the snake MDP of the built-in sim config, which the virtual
/// robot acts in.
fn env() -> EnvArgs {
    EnvArgs {
        env: EnvKind::Snake,
        ..EnvArgs::default()
    }
}

/// The fault suite's fleet and environment, as the hostile payloads target them.
pub fn target() -> anyhow::Result<Target> {
    let spec = env().spec()?;
    Ok(Target {
        fleet: FLEET.into(),
        env_hash: spec.fingerprint(),
        spec: *spec.ram.spec(),
    })
}

/// Writes `<kind>-<n>.bin` for every hostile kind but [`Hostile::Oversize`].
pub fn write_corpus(dir: &Path, seed: u64) -> anyhow::Result<usize> {
    std::fs::create_dir_all(dir)?;
    let t = target()?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut n = 0;
    for kind in Hostile::ALL.into_iter().filter(|&k| k != Hostile::Oversize) {
        for i in 0..3 {
            std::fs::write(
                dir.join(format!("{}-{i}.bin", kind.name())),
                t.payload(kind, &mut rng),
            )?;
            n += 1;
        }
    }
    Ok(n)
}

/// Recovery times of one kind of fault.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Recovery {
    /// Faults injected.
    pub count: u32,
    /// Faults that recovered within the bound.
    pub recovered: u32,
    /// Mean time to recover (s).
    pub mean_s: f64,
    /// Longest time to recover (s).
    pub max_s: f64,
}

impl Recovery {
    fn add(&mut self, t: Option<f64>) {
        self.count += 1;
        if let Some(t) = t {
            self.mean_s = (self.mean_s * self.recovered as f64 + t) / (self.recovered + 1) as f64;
            self.recovered += 1;
            self.max_s = self.max_s.max(t);
        }
    }
}

/// The fault suite's report.
#[derive(Debug, Clone, Default, Serialize)]
pub struct FaultReport {
    /// Seconds of fault injection.
    pub duration_s: f64,
    /// The schedule's seed.
    pub seed: u64,
    /// Transitions (sim and real) acknowledged but missing from the final counts (must be 0).
    pub acked_lost: u64,
    /// Transitions in the final counts beyond the reference (must be 0).
    pub counted_twice: u64,
    /// Real transitions the robot journaled but missing from the final counts (must be 0).
    pub real_lost: u64,
    /// Learner panics or unclean exits (must be 0).
    pub learner_panics: u64,
    /// Faults that did not recover within the bound (must be 0).
    pub unrecovered: u32,
    /// Recovery by fault kind ([`Fault::name`]).
    pub recovery: BTreeMap<String, Recovery>,
    /// Transitions acknowledged over the run.
    pub acked_transitions: u64,
    /// Transitions in the learner's final counts.
    pub final_transitions: u64,
    /// Real transitions the robot journaled (seen on the wire, or left in its journal).
    pub real_journaled: u64,
    /// The robot's transitions in the final counts.
    pub real_final: u64,
    /// Real transitions in the journal's files after the drain: acknowledged records stay
    /// on disk until their segment is closed (a restart would resend them, the learner
    /// drops them as duplicates), unacknowledged ones until acknowledged.
    pub real_on_disk: u64,
    /// Real transitions the last bridge still had unacknowledged when it exited (from its
    /// summary; none if it printed none).
    pub real_unacked_at_exit: Option<u64>,
    /// Robot bridge processes run (restarts + 1).
    pub bridge_runs: u32,
    /// Real transitions the learner first got from a restarted bridge's journal: made by a
    /// process killed before they got out (kill_bridge_cut).
    pub real_from_journal: u64,
    /// Transitions the tap saw that the learner never folded: batches of killed sim
    /// workers that were never acknowledged (allowed to be lost).
    pub unacked_lost: u64,
    /// Hostile payloads sent.
    pub hostile_sent: u64,
    /// Exact replays of earlier batches sent.
    pub replays_sent: u64,
    /// Transitions of the hostile senders in the final counts (must be 0).
    pub hostile_folded: u64,
    /// Rejections in the final checkpoint (counters since its last write survive only if
    /// checkpointed).
    pub rejected_in_checkpoint: u64,
    /// Whether every must-be-zero figure is zero.
    pub pass: bool,
}

/// One kind of fault.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fault {
    /// SIGKILL the learner, restart it from its checkpoint.
    KillLearner,
    /// SIGKILL a sim worker, restart it (a new run).
    KillWorker,
    /// SIGKILL the robot bridge, restart it on its journal.
    KillBridge,
    /// Cut the robot bridge off, SIGKILL it while its last transitions are only in its
    /// journal, restore the link, restart it on the journal.
    KillBridgeCut,
    /// SIGKILL the edge router, restart it on the same port.
    KillRouter,
    /// Cut the robot bridge and `w2` off from the learner, then restore the link.
    Cut,
    /// Hostile payloads and replays on the transition keys.
    Flood,
}

impl Fault {
    /// Every kind: one round of the schedule.
    pub const ALL: [Fault; 7] = [
        Fault::KillLearner,
        Fault::KillWorker,
        Fault::KillBridge,
        Fault::KillBridgeCut,
        Fault::KillRouter,
        Fault::Cut,
        Fault::Flood,
    ];

    /// The name in the report.
    pub fn name(self) -> &'static str {
        match self {
            Fault::KillLearner => "kill_learner",
            Fault::KillWorker => "kill_worker",
            Fault::KillBridge => "kill_bridge",
            Fault::KillBridgeCut => "kill_bridge_cut",
            Fault::KillRouter => "kill_router",
            Fault::Cut => "cut",
            Fault::Flood => "flood",
        }
    }
}

/// What the tap's subscribers collect.
struct Observed {
    reference: Ingestor,
    /// Recent legitimate payloads, for replays.
    recent: VecDeque<Vec<u8>>,
    /// Highest acknowledged transitions per (sender, run).
    acked: HashMap<(String, u64), u64>,
    /// Largest sim_transitions of any policy.
    max_policy_transitions: u64,
    /// Run ids of the robot bridge seen, and those of bridge processes since killed.
    robot_runs: HashSet<u64>,
    dead_robot_runs: HashSet<u64>,
    /// Real transitions first seen from a killed bridge process's run: a later process
    /// resent them from the journal.
    real_from_journal: u64,
    /// Transitions of every robot batch known journaled, by (run, seq): seen on the wire
    /// (the bridge journals a batch before it publishes it) or read from the journal files.
    journaled: HashMap<(u64, u64), u64>,
}

const WORKERS: [&str; 3] = ["w0", "w1", "w2"];
/// The robot bridge's id.
const ROBOT: &str = "pi";
/// Every legitimate sender.
const SENDERS: [&str; 4] = ["w0", "w1", "w2", ROBOT];
/// The senders behind the proxy.
const CUT_OFF: [&str; 2] = [ROBOT, "w2"];
const FLEET: &str = "faults";

/// The suite's processes: how to (re)start each role.
struct Cluster {
    exe: PathBuf,
    dir: PathBuf,
    /// The tap router's endpoint (the learner's).
    tap: String,
    /// The edge router's port (the senders').
    edge_port: u16,
    /// The proxy's endpoint (to the edge router).
    proxied: String,
    /// Processes started per role.
    runs: HashMap<String, u32>,
}

impl Cluster {
    fn edge(&self) -> String {
        format!("tcp/127.0.0.1:{}", self.edge_port)
    }

    fn checkpoint(&self) -> PathBuf {
        self.dir.join("learner.ckpt")
    }

    fn journal(&self) -> PathBuf {
        self.dir.join(format!("{ROBOT}-journal"))
    }

    fn runs(&self, role: &str) -> u32 {
        self.runs.get(role).copied().unwrap_or(0)
    }

    /// Starts role `learner`, `router`, a worker id or [`ROBOT`]; logs go to
    /// `<dir>/<role>-<n>.{out,log}`.
    fn spawn(&mut self, role: &str) -> anyhow::Result<ChildProc> {
        let n = {
            let n = self.runs.entry(role.to_owned()).or_default();
            *n += 1;
            *n
        };
        let s = |v: &[&str]| v.iter().map(|x| x.to_string()).collect::<Vec<_>>();
        let a = match role {
            "learner" => {
                let mut a = s(&["learner"]);
                a.extend(client_args(&self.tap));
                a.extend(env().to_cli());
                a.extend(s(&[
                    "--checkpoint",
                    &self.checkpoint().display().to_string(),
                    "--publish-interval-ms",
                    "200",
                    "--ack-interval-ms",
                    "200",
                ]));
                a
            }
            "router" => s(&[
                "router",
                "--fleet",
                FLEET,
                "--listen",
                &self.edge(),
                "--connect",
                &self.tap,
            ]),
            ROBOT => {
                let mut a = s(&["robot-bridge"]);
                a.extend(client_args(&self.proxied));
                a.extend(s(&[
                    "--id",
                    ROBOT,
                    "--journal-dir",
                    &self.journal().display().to_string(),
                    "--drain-ms",
                    "10000",
                ]));
                a
            }
            id => {
                let ep = if CUT_OFF.contains(&id) {
                    self.proxied.clone()
                } else {
                    self.edge()
                };
                let mut a = s(&["sim-worker"]);
                a.extend(client_args(&ep));
                a.extend(env().to_cli());
                // Two snakes at 10 primitives/s each: three workers, the learner and the
                // robot keep up on two cores.
                a.extend(s(&[
                    "--id",
                    id,
                    "--seed",
                    &n.to_string(),
                    "--rate",
                    "10",
                    "--envs",
                    "2",
                    "--resend-after-ms",
                    "1000",
                    "--drain-ms",
                    "6000",
                ]));
                a
            }
        };
        ChildProc::spawn(&format!("{role}-{n}"), &self.exe, &a, &self.dir)
    }

    /// Starts the edge router and waits (bounded) until it accepts connections; a restart
    /// that loses the race for its port is retried.
    async fn start_router(&mut self, within: Duration) -> anyhow::Result<ChildProc> {
        let deadline = Instant::now() + within;
        let mut router = self.spawn("router")?;
        loop {
            if std::net::TcpStream::connect(("127.0.0.1", self.edge_port)).is_ok() {
                return Ok(router);
            }
            anyhow::ensure!(
                Instant::now() < deadline,
                "the edge router did not listen within {within:?}"
            );
            if router.exited().is_some() {
                router = self.spawn("router")?;
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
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
    let router = open_router(&ZenohArgs {
        fleet: FLEET.into(),
        listen: vec![tap.clone()],
        ..ZenohArgs::default()
    })
    .await?;
    let edge_port = free_port()?;
    let proxy = Proxy::start(([127, 0, 0, 1], edge_port).into()).await?;
    let obs = Arc::new(Mutex::new(Observed {
        reference: Ingestor::new(IngestConfig {
            fleet: FLEET.into(),
            env_hash: target.env_hash,
            spec: target.spec,
        }),
        recent: VecDeque::new(),
        acked: HashMap::new(),
        max_policy_transitions: 0,
        robot_runs: HashSet::new(),
        dead_robot_runs: HashSet::new(),
        real_from_journal: 0,
        journaled: HashMap::new(),
    }));
    let _subs = subscribe(&router, &keys, &obs).await?;

    let mut cluster = Cluster {
        exe: std::env::current_exe()?,
        dir: dir.clone(),
        tap,
        edge_port,
        proxied: format!("tcp/{}", proxy.listen),
        runs: HashMap::new(),
    };
    let within = Duration::from_secs_f64(args.recover_within);
    let mut edge = cluster.start_router(within).await?;
    let mut learner = cluster.spawn("learner")?;
    let mut senders: BTreeMap<&str, ChildProc> = BTreeMap::new();
    for id in SENDERS {
        senders.insert(id, cluster.spawn(id)?);
    }
    wait_until(within * 2, || obs_now(&obs).max_policy_transitions > 0)
        .await
        .context("the cluster never published a policy")?;

    let mut rng = ChaCha8Rng::seed_from_u64(args.seed);
    let mut report = FaultReport {
        seed: args.seed,
        ..FaultReport::default()
    };
    let pause = |rng: &mut ChaCha8Rng, ms: std::ops::Range<u64>| {
        Duration::from_millis(rng.random_range(ms))
    };
    let mut round: Vec<Fault> = Vec::new();
    let started = Instant::now();
    let bar = indicatif::ProgressBar::new(args.duration.ceil() as u64);
    while started.elapsed().as_secs_f64() < args.duration {
        bar.set_position(started.elapsed().as_secs());
        if round.is_empty() {
            round = Fault::ALL.to_vec();
            round.shuffle(&mut rng);
        }
        let fault = round.pop().expect("a round is never empty");
        tokio::time::sleep(pause(&mut rng, 300..1500)).await;
        let t0;
        let ok = match fault {
            Fault::KillLearner => {
                learner.kill();
                tokio::time::sleep(pause(&mut rng, 200..2000)).await;
                // Caught up: a policy resting on more than the tap had seen at the restart.
                let before = lock(&obs).reference.state().sim_transitions;
                learner = cluster.spawn("learner")?;
                t0 = Instant::now();
                wait_until(within, || obs_now(&obs).max_policy_transitions > before).await
            }
            Fault::KillWorker => {
                let id = WORKERS[rng.random_range(0..WORKERS.len())];
                if let Some(w) = senders.get_mut(id) {
                    w.kill();
                }
                tokio::time::sleep(pause(&mut rng, 100..1000)).await;
                let runs_before = runs_of(&obs_now(&obs).acked, id);
                senders.insert(id, cluster.spawn(id)?);
                t0 = Instant::now();
                wait_until(within, || runs_of(&obs_now(&obs).acked, id) > runs_before).await
            }
            Fault::KillBridge | Fault::KillBridgeCut => {
                let cut = fault == Fault::KillBridgeCut;
                if cut {
                    proxy.cut();
                    // Longer than a motion primitive: the robot journals at least one
                    // transition nobody else has.
                    tokio::time::sleep(pause(&mut rng, 2500..4000)).await;
                }
                if let Some(b) = senders.get_mut(ROBOT) {
                    b.kill();
                }
                if cut {
                    proxy.restore();
                }
                tokio::time::sleep(pause(&mut rng, 200..2000)).await;
                let before = robot_killed(&obs, &cluster.journal())?;
                senders.insert(ROBOT, cluster.spawn(ROBOT)?);
                t0 = Instant::now();
                wait_until(within, || acked_beyond(&obs, &before)).await
            }
            Fault::KillRouter => {
                edge.kill();
                tokio::time::sleep(pause(&mut rng, 200..2000)).await;
                let before = tap_counts(&obs, &SENDERS);
                t0 = Instant::now();
                edge = cluster.start_router(within).await?;
                wait_until(within.saturating_sub(t0.elapsed()), || {
                    acked_beyond(&obs, &before)
                })
                .await
            }
            Fault::Cut => {
                proxy.cut();
                tokio::time::sleep(pause(&mut rng, 1000..4000)).await;
                // Everything the cut-off senders got through before the cut: only
                // transitions sent after the restore can be acknowledged beyond it.
                let before = tap_counts(&obs, &CUT_OFF);
                proxy.restore();
                t0 = Instant::now();
                wait_until(within, || acked_beyond(&obs, &before)).await
            }
            Fault::Flood => {
                let before = obs_now(&obs).max_policy_transitions;
                flood(
                    &router,
                    &keys,
                    &target,
                    &obs,
                    args.flood,
                    &mut rng,
                    &mut report,
                )
                .await?;
                t0 = Instant::now();
                wait_until(within, || obs_now(&obs).max_policy_transitions > before).await
            }
        };
        let took = ok.ok().map(|_| t0.elapsed());
        tracing::info!(kind = fault.name(), took = ?took, "fault");
        report
            .recovery
            .entry(fault.name().to_owned())
            .or_default()
            .add(took.map(|d| d.as_secs_f64()));
    }
    bar.finish_and_clear();
    report.duration_s = started.elapsed().as_secs_f64();

    // Drain: every sender stops and waits for its last acks (the robot for its whole
    // journal), then the learner checkpoints.
    proxy.restore();
    for s in senders.values() {
        s.terminate();
    }
    for s in senders.values_mut() {
        s.wait_or_kill(Duration::from_secs(20));
    }
    tokio::time::sleep(Duration::from_millis(500)).await;
    learner.terminate();
    let clean = learner
        .wait_or_kill(Duration::from_secs(20))
        .is_some_and(|s| s.success());
    edge.terminate();
    edge.wait_or_kill(Duration::from_secs(5));
    report.learner_panics = (1..=cluster.runs("learner"))
        .filter(|n| {
            std::fs::read_to_string(dir.join(format!("learner-{n}.log")))
                .is_ok_and(|l| l.contains("panicked"))
        })
        .count() as u64
        + u64::from(!clean);
    report.bridge_runs = cluster.runs(ROBOT);
    report.real_from_journal = lock(&obs).real_from_journal;
    let fin = Checkpoint::load(&cluster.checkpoint())?.context("the learner left no checkpoint")?;
    let final_per_worker = tally(&mut report, &fin, &obs_now(&obs));
    compare_with_reference(&mut report, &fin, &obs);
    report.real_on_disk = read_journal(&obs, &cluster.journal())?;
    let journaled: u64 = lock(&obs).journaled.values().sum();
    report.real_journaled = journaled;
    report.real_unacked_at_exit = unacked_at_exit(&dir, report.bridge_runs);
    report.real_final = final_per_worker.get(ROBOT).copied().unwrap_or(0);
    report.real_lost = journaled.saturating_sub(report.real_final);
    report.unrecovered = report
        .recovery
        .values()
        .map(|r| r.count - r.recovered)
        .sum();
    report.pass = report.acked_lost == 0
        && report.counted_twice == 0
        && report.real_lost == 0
        && report.learner_panics == 0
        && report.hostile_folded == 0
        && report.unrecovered == 0;
    router.close().await.map_err(anyhow::Error::from_boxed)?;
    if let Some(path) = &args.json {
        std::fs::write(path, serde_json::to_vec_pretty(&report)?)?;
    }
    print_report(&report, &dir);
    Ok(report)
}

fn client_args(endpoint: &str) -> Vec<String> {
    let mut z = ZenohArgs::connecting_to(FLEET, endpoint);
    z.mode = Some(keyexprs::runtime::Mode::Client);
    z.to_cli()
}

fn lock(obs: &Mutex<Observed>) -> std::sync::MutexGuard<'_, Observed> {
    obs.lock().unwrap_or_else(|e| e.into_inner())
}

/// A snapshot of what was observed (the lock held only for the copy).
struct ObsNow {
    acked: HashMap<(String, u64), u64>,
    max_policy_transitions: u64,
}

fn obs_now(obs: &Mutex<Observed>) -> ObsNow {
    let o = lock(obs);
    ObsNow {
        acked: o.acked.clone(),
        max_policy_transitions: o.max_policy_transitions,
    }
}

fn runs_of(acked: &HashMap<(String, u64), u64>, worker: &str) -> usize {
    acked.keys().filter(|(w, _)| w == worker).count()
}

fn acked_of(acked: &HashMap<(String, u64), u64>, worker: &str) -> u64 {
    acked
        .iter()
        .filter(|((w, _), _)| w == worker)
        .map(|(_, &t)| t)
        .sum()
}

/// Transitions of each of `senders` the tap has seen (the reference's counts).
fn tap_counts(obs: &Mutex<Observed>, senders: &[&'static str]) -> Vec<(&'static str, u64)> {
    let seen: HashMap<String, u64> = lock(obs)
        .reference
        .worker_transitions()
        .into_iter()
        .collect();
    senders
        .iter()
        .map(|&s| (s, seen.get(s).copied().unwrap_or(0)))
        .collect()
}

/// Before a bridge restart (whatever the killed process had published has arrived): marks
/// every bridge run seen so far dead, reads the journal files it left, and returns the
/// tap's count of the robot's transitions.
fn robot_killed(obs: &Mutex<Observed>, journal: &Path) -> anyhow::Result<Vec<(&'static str, u64)>> {
    {
        let mut o = lock(obs);
        let runs: Vec<u64> = o.robot_runs.iter().copied().collect();
        o.dead_robot_runs.extend(runs);
    }
    read_journal(obs, journal)?;
    Ok(tap_counts(obs, &[ROBOT]))
}

/// Whether every sender has had more transitions acknowledged than the tap had seen from it
/// at `before`: the learner folds only what passed the tap, so something sent since.
fn acked_beyond(obs: &Mutex<Observed>, before: &[(&'static str, u64)]) -> bool {
    let now = obs_now(obs);
    before.iter().all(|&(s, b)| acked_of(&now.acked, s) > b)
}

/// Polls `ok` every 20 ms for at most `limit`.
async fn wait_until(limit: Duration, ok: impl Fn() -> bool) -> anyhow::Result<()> {
    let deadline = Instant::now() + limit;
    while !ok() {
        anyhow::ensure!(Instant::now() < deadline, "not within {limit:?}");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    Ok(())
}

/// Reads the robot's journal files (the bridge is not running): every record goes into
/// `journaled`; returns the transitions in them.
fn read_journal(obs: &Mutex<Observed>, dir: &Path) -> anyhow::Result<u64> {
    let j = JournalConfig::default();
    let mut journal = Journal::open(dir, j.max_bytes, j.segment_bytes, j.fsync)
        .with_context(|| format!("the robot's journal {}", dir.display()))?;
    let on_disk = journal.unacked_transitions();
    let mut o = lock(obs);
    for p in journal.due(Instant::now(), Duration::ZERO) {
        let b = decode::<TransitionBatch>(&p)?;
        o.journaled
            .insert((b.run_id, b.seq), b.transitions.len() as u64);
    }
    Ok(on_disk)
}

/// Unacknowledged transitions in the summary the `n`th bridge printed at its exit.
fn unacked_at_exit(dir: &Path, n: u32) -> Option<u64> {
    let out = std::fs::read_to_string(dir.join(format!("{ROBOT}-{n}.out"))).ok()?;
    let summary: serde_json::Value = serde_json::from_str(out.lines().last()?).ok()?;
    summary["journal"]["unacked_transitions"].as_u64()
}

/// The tap's subscribers: transitions into the reference, acks, policies.
async fn subscribe(
    router: &zenoh::Session,
    keys: &FleetKeys,
    obs: &Arc<Mutex<Observed>>,
) -> anyhow::Result<Vec<zenoh::pubsub::Subscriber<()>>> {
    let o = obs.clone();
    let transitions = router
        .declare_subscriber(keys.all_transitions())
        .callback(move |s| {
            let bytes = s.payload().to_bytes().into_owned();
            let mut o = lock(&o);
            if let Ok(IngestOutcome::Folded {
                source,
                transitions,
            }) = o.reference.ingest(&bytes)
            {
                let robot_batch = match decode::<TransitionBatch>(&bytes) {
                    Ok(b) if source == Source::Real && b.worker_id == ROBOT => {
                        Some((b.run_id, b.seq))
                    }
                    _ => None,
                };
                if let Some((run, seq)) = robot_batch {
                    o.journaled.insert((run, seq), transitions as u64);
                    o.robot_runs.insert(run);
                    if o.dead_robot_runs.contains(&run) {
                        o.real_from_journal += transitions as u64;
                    }
                }
                if o.recent.len() == 256 {
                    o.recent.pop_front();
                }
                o.recent.push_back(bytes);
            }
        })
        .await
        .map_err(anyhow::Error::from_boxed)?;
    let o = obs.clone();
    let acks = router
        .declare_subscriber(keys.all_acks())
        .callback(move |s| {
            if let Ok(ack) = decode::<Ack>(&s.payload().to_bytes()) {
                let mut o = lock(&o);
                for r in ack.runs {
                    let e = o
                        .acked
                        .entry((ack.worker_id.clone(), r.run_id))
                        .or_default();
                    *e = (*e).max(r.transitions);
                }
            }
        })
        .await
        .map_err(anyhow::Error::from_boxed)?;
    let o = obs.clone();
    let policies = router
        .declare_subscriber(keys.policy())
        .callback(move |s| {
            if let Ok(p) = decode::<Policy>(&s.payload().to_bytes()) {
                let mut o = lock(&o);
                o.max_policy_transitions = o.max_policy_transitions.max(p.sim_transitions);
            }
        })
        .await
        .map_err(anyhow::Error::from_boxed)?;
    Ok(vec![transitions, acks, policies])
}

/// Sends `n` hostile payloads, on the sim and real keys of every sender, and a few exact
/// replays of earlier batches.
async fn flood(
    router: &zenoh::Session,
    keys: &FleetKeys,
    target: &Target,
    obs: &Mutex<Observed>,
    n: usize,
    rng: &mut ChaCha8Rng,
    report: &mut FaultReport,
) -> anyhow::Result<()> {
    let replays: Vec<Vec<u8>> = lock(obs)
        .recent
        .iter()
        .rev()
        .take(n / 10 + 1)
        .cloned()
        .collect();
    for i in 0..n {
        let kind = Hostile::ALL[rng.random_range(0..Hostile::ALL.len())];
        let source = if i % 2 == 0 {
            Source::Sim
        } else {
            Source::Real
        };
        let key = keys.transitions(source, SENDERS[i % SENDERS.len()])?;
        router
            .put(&key, target.payload(kind, rng))
            .await
            .map_err(anyhow::Error::from_boxed)?;
        report.hostile_sent += 1;
    }
    for p in replays {
        router
            .put(keys.transitions(Source::Sim, "w0")?, p)
            .await
            .map_err(anyhow::Error::from_boxed)?;
        report.replays_sent += 1;
    }
    Ok(())
}

/// Compares the final checkpoint with every acknowledgement seen; returns the final
/// transitions per sender.
fn tally(report: &mut FaultReport, fin: &Checkpoint, now: &ObsNow) -> HashMap<String, u64> {
    let final_per_worker: HashMap<String, u64> = {
        let ing = Ingestor::resume(
            IngestConfig {
                fleet: fin.fleet.clone(),
                env_hash: fin.env_hash,
                spec: *fin.ingest.sim.spec(),
            },
            fin.ingest.clone(),
        );
        ing.map(|i| i.worker_transitions().into_iter().collect())
            .unwrap_or_default()
    };
    let mut acked_per_worker: HashMap<&str, u64> = HashMap::new();
    for ((w, _), t) in &now.acked {
        *acked_per_worker.entry(w).or_default() += t;
    }
    report.acked_transitions = acked_per_worker.values().sum();
    report.acked_lost = acked_per_worker
        .iter()
        .map(|(w, &a)| a.saturating_sub(final_per_worker.get(*w).copied().unwrap_or(0)))
        .sum();
    report.final_transitions = fin.ingest.sim_transitions + fin.ingest.real_transitions;
    report.hostile_folded = final_per_worker
        .iter()
        .filter(|(w, _)| !SENDERS.contains(&w.as_str()))
        .map(|(_, &t)| t)
        .sum();
    report.rejected_in_checkpoint = fin.ingest.rejected.total();
    final_per_worker
}

/// Cell-wise excess of the final counts over the reference, and what the tap saw that the
/// learner never folded.
fn compare_with_reference(report: &mut FaultReport, fin: &Checkpoint, obs: &Mutex<Observed>) {
    let o = lock(obs);
    let r = o.reference.state();
    let excess = |a: &agents::model::CountTable, b: &agents::model::CountTable| -> f64 {
        a.as_slice()
            .iter()
            .zip(b.as_slice())
            .map(|(x, y)| (x - y).max(0.0))
            .sum()
    };
    report.counted_twice =
        (excess(&fin.ingest.sim, &r.sim) + excess(&fin.ingest.real, &r.real)).round() as u64;
    report.unacked_lost = (r.sim_transitions + r.real_transitions)
        .saturating_sub(fin.ingest.sim_transitions + fin.ingest.real_transitions);
}

fn print_report(r: &FaultReport, dir: &Path) {
    println!(
        "fault suite: {:.0} s of faults, seed {} (logs: {})",
        r.duration_s,
        r.seed,
        dir.display()
    );
    println!("  acknowledged data lost     {}", r.acked_lost);
    println!("  transitions counted twice  {}", r.counted_twice);
    println!(
        "  real transitions lost      {}  (journaled {}, in the final counts {}, {} bridge runs, {} delivered from a killed run's journal)",
        r.real_lost, r.real_journaled, r.real_final, r.bridge_runs, r.real_from_journal
    );
    println!(
        "  real: unacknowledged at the last bridge's exit {}, still in the journal's files {}",
        r.real_unacked_at_exit
            .map_or_else(|| "? (no summary)".to_owned(), |n| n.to_string()),
        r.real_on_disk
    );
    println!("  learner panics             {}", r.learner_panics);
    println!("  hostile transitions folded {}", r.hostile_folded);
    println!("  unrecovered faults         {}", r.unrecovered);
    for (kind, rec) in &r.recovery {
        println!(
            "  {kind:<15} x{:<3} recovered {:<3} mean {:.2} s  max {:.2} s",
            rec.count, rec.recovered, rec.mean_s, rec.max_s
        );
    }
    println!(
        "  acked {}  final {}  unacked lost with killed workers {}  hostile {}  replays {}  rejected (checkpointed) {}",
        r.acked_transitions, r.final_transitions, r.unacked_lost, r.hostile_sent, r.replays_sent, r.rejected_in_checkpoint
    );
    println!("  {}", if r.pass { "PASS" } else { "FAIL" });
}
