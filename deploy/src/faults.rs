//! `snakectl faults`: the fault suite. A local cluster (the router in this process, a learner
//! with a checkpoint and three sim workers as child processes, one of them behind a
//! [`Proxy`]) runs while a seeded schedule injects one fault at a time:
//!
//! - **kill**: SIGKILL the learner or a worker at a random time, restart it after a pause;
//! - **cut**: cut the proxied worker off from the learner for 1-4 s;
//! - **flood**: a burst of hostile payloads ([`crate::flood`]) and exact replays of batches
//!   already sent, on the transition keys.
//!
//! The router's own subscriber feeds a *reference* [`Ingestor`] with every payload routed:
//! the learner that never crashes. At the end (workers drained, learner stopped) the report
//! compares the learner's final checkpoint against it and against every acknowledgement
//! seen on the wire:
//!
//! - *acknowledged data lost*: per worker, transitions acknowledged (by any learner
//!   incarnation) minus transitions in the final counts, when positive; must be 0;
//! - *counted twice*: per count-table cell, final minus reference, when positive (every
//!   transition adds one to one cell); must be 0;
//! - *learner panics*: `panicked` in any learner log, or a failed clean exit; must be 0;
//! - *hostile transitions folded*: transitions of any sender but the suite's workers in the
//!   final counts; must be 0;
//! - *time to recover*: per fault, from its end (restart, restore, last hostile payload) to
//!   the first sign of health: a policy resting on more transitions than the router had seen
//!   at the restart (learner kill) or than any policy before (flood), an acknowledgement of the restarted run (worker kill), an acknowledgement of
//!   transitions the cut worker sent after the restore (cut).

use crate::children::{free_port, ChildProc};
use crate::flood::{Hostile, Target};
use crate::proxy::Proxy;
use crate::router::open_router;
use anyhow::Context;
use keyexprs::{decode, Ack, FleetKeys, Policy, Source, ZenohArgs};
use learner::{Checkpoint, IngestConfig, Ingestor};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use sim::worker::EnvArgs;
use std::collections::{BTreeMap, HashMap, VecDeque};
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
    /// Where the nodes' logs and the checkpoint go [default: a new temp directory].
    #[arg(long, value_name = "DIR")]
    pub dir: Option<PathBuf>,
    /// Also write the report as JSON here.
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
    /// Instead of running: write the hostile-payload corpus (three of each kind but the
    /// oversize one, against this suite's fleet and the default grid) to this directory.
    #[arg(long, value_name = "DIR")]
    pub write_corpus: Option<PathBuf>,
}

/// The fault suite's fleet and environment, as the hostile payloads target them.
pub fn target() -> anyhow::Result<Target> {
    let spec = EnvArgs::default().spec()?;
    Ok(Target {
        fleet: FLEET.into(),
        env_hash: keyexprs::env_hash(&spec),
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
    /// Transitions acknowledged but missing from the final counts (must be 0).
    pub acked_lost: u64,
    /// Transitions in the final counts beyond the reference (must be 0).
    pub counted_twice: u64,
    /// Learner panics or unclean exits (must be 0).
    pub learner_panics: u64,
    /// Faults that did not recover within the bound (must be 0).
    pub unrecovered: u32,
    /// Recovery by fault kind (`kill_learner`, `kill_worker`, `cut`, `flood`).
    pub recovery: BTreeMap<String, Recovery>,
    /// Transitions acknowledged over the run.
    pub acked_transitions: u64,
    /// Transitions in the learner's final counts.
    pub final_transitions: u64,
    /// Transitions the router saw that the learner never folded: batches of killed workers
    /// that were never acknowledged (allowed to be lost).
    pub unacked_lost: u64,
    /// Hostile payloads sent, and exact replays of earlier batches.
    pub hostile_sent: u64,
    /// Replays of earlier batches sent.
    pub replays_sent: u64,
    /// Transitions of the hostile senders in the final counts (must be 0).
    pub hostile_folded: u64,
    /// Rejections in the final checkpoint (counters since its last write survive only if
    /// checkpointed).
    pub rejected_in_checkpoint: u64,
    /// Whether every must-be-zero figure is zero.
    pub pass: bool,
}

/// What the router-side subscribers collect.
struct Observed {
    reference: Ingestor,
    /// Recent legitimate payloads, for replays.
    recent: VecDeque<Vec<u8>>,
    /// Highest acknowledged transitions per (worker, run).
    acked: HashMap<(String, u64), u64>,
    /// Newest policy: (version, sim_transitions).
    policy: (u64, u64),
    /// Largest sim_transitions of any policy.
    max_policy_transitions: u64,
}

const WORKERS: [&str; 3] = ["w0", "w1", "w2"];
/// The worker that connects through the proxy.
const CUT_WORKER: &str = "w2";
const FLEET: &str = "faults";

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
    let port = free_port()?;
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let router = open_router(&ZenohArgs {
        fleet: FLEET.into(),
        listen: vec![endpoint.clone()],
        ..ZenohArgs::default()
    })
    .await?;
    let proxy = Proxy::start(([127, 0, 0, 1], port).into()).await?;
    let proxied = format!("tcp/{}", proxy.listen);
    let obs = Arc::new(Mutex::new(Observed {
        reference: Ingestor::new(IngestConfig {
            fleet: FLEET.into(),
            env_hash: target.env_hash,
            spec: target.spec,
        }),
        recent: VecDeque::new(),
        acked: HashMap::new(),
        policy: (0, 0),
        max_policy_transitions: 0,
    }));
    let _subs = subscribe(&router, &keys, &obs).await?;

    let exe = std::env::current_exe()?;
    let ckpt = dir.join("learner.ckpt");
    let mut learner_runs = 0u32;
    let spawn_learner = |n: u32| {
        let mut a = vec!["learner".to_owned()];
        a.extend(client_args(&endpoint));
        a.extend(
            [
                "--checkpoint",
                &ckpt.display().to_string(),
                "--publish-interval-ms",
                "200",
                "--ack-interval-ms",
                "200",
            ]
            .map(String::from),
        );
        ChildProc::spawn(&format!("learner-{n}"), &exe, &a, &dir)
    };
    let worker_runs: Mutex<HashMap<&str, u32>> = Mutex::default();
    let spawn_worker = |id: &'static str| {
        let n = {
            let mut runs = worker_runs.lock().unwrap_or_else(|e| e.into_inner());
            let n = runs.entry(id).or_default();
            *n += 1;
            *n
        };
        let ep = if id == CUT_WORKER {
            &proxied
        } else {
            &endpoint
        };
        let mut a = vec!["sim-worker".to_owned()];
        a.extend(client_args(ep));
        a.extend(
            [
                "--id",
                id,
                "--seed",
                &n.to_string(),
                "--rate",
                "300",
                "--envs",
                "2",
                "--resend-after-ms",
                "1000",
                "--drain-ms",
                "6000",
            ]
            .map(String::from),
        );
        ChildProc::spawn(&format!("{id}-{n}"), &exe, &a, &dir)
    };
    let mut learner = spawn_learner(learner_runs)?;
    let mut workers: BTreeMap<&str, ChildProc> = BTreeMap::new();
    for id in WORKERS {
        workers.insert(id, spawn_worker(id)?);
    }
    let within = Duration::from_secs_f64(args.recover_within);
    wait_until(within * 2, || obs_now(&obs).max_policy_transitions > 0)
        .await
        .context("the cluster never published a policy")?;

    let mut rng = ChaCha8Rng::seed_from_u64(args.seed);
    let mut report = FaultReport {
        seed: args.seed,
        ..FaultReport::default()
    };
    let started = Instant::now();
    let bar = indicatif::ProgressBar::new(args.duration.ceil() as u64);
    while started.elapsed().as_secs_f64() < args.duration {
        bar.set_position(started.elapsed().as_secs());
        tokio::time::sleep(Duration::from_millis(rng.random_range(300..1500))).await;
        let (kind, took) = match rng.random_range(0..4) {
            0 => {
                learner.kill();
                tokio::time::sleep(Duration::from_millis(rng.random_range(200..2000))).await;
                // Caught up: a policy resting on more than the router had seen at the restart.
                let before = obs
                    .lock()
                    .unwrap_or_else(|e| e.into_inner())
                    .reference
                    .state()
                    .sim_transitions;
                learner_runs += 1;
                learner = spawn_learner(learner_runs)?;
                let t0 = Instant::now();
                let ok = wait_until(within, || obs_now(&obs).max_policy_transitions > before).await;
                ("kill_learner", ok.ok().map(|_| t0.elapsed()))
            }
            1 => {
                let id = WORKERS[rng.random_range(0..WORKERS.len())];
                if let Some(w) = workers.get_mut(id) {
                    w.kill();
                }
                tokio::time::sleep(Duration::from_millis(rng.random_range(100..1000))).await;
                let runs_before = runs_of(&obs_now(&obs).acked, id);
                workers.insert(id, spawn_worker(id)?);
                let t0 = Instant::now();
                let ok =
                    wait_until(within, || runs_of(&obs_now(&obs).acked, id) > runs_before).await;
                ("kill_worker", ok.ok().map(|_| t0.elapsed()))
            }
            2 => {
                proxy.cut();
                tokio::time::sleep(Duration::from_millis(rng.random_range(1000..4000))).await;
                // Everything the cut worker got through before the cut: only transitions
                // sent after the restore can be acknowledged beyond it.
                let before = reference_of(&obs, CUT_WORKER);
                proxy.restore();
                let t0 = Instant::now();
                let ok = wait_until(within, || {
                    acked_of(&obs_now(&obs).acked, CUT_WORKER) > before
                })
                .await;
                ("cut", ok.ok().map(|_| t0.elapsed()))
            }
            _ => {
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
                let t0 = Instant::now();
                let ok = wait_until(within, || obs_now(&obs).max_policy_transitions > before).await;
                ("flood", ok.ok().map(|_| t0.elapsed()))
            }
        };
        tracing::info!(kind, took = ?took, "fault");
        report
            .recovery
            .entry(kind.to_owned())
            .or_default()
            .add(took.map(|d| d.as_secs_f64()));
    }
    bar.finish_and_clear();
    report.duration_s = started.elapsed().as_secs_f64();

    // Drain: every worker stops and waits for its last acks, then the learner checkpoints.
    proxy.restore();
    for w in workers.values() {
        w.terminate();
    }
    for w in workers.values_mut() {
        w.wait_or_kill(Duration::from_secs(15));
    }
    tokio::time::sleep(Duration::from_millis(500)).await;
    learner.terminate();
    let clean = learner
        .wait_or_kill(Duration::from_secs(20))
        .is_some_and(|s| s.success());
    report.learner_panics = (0..=learner_runs)
        .filter(|n| {
            std::fs::read_to_string(dir.join(format!("learner-{n}.log")))
                .is_ok_and(|l| l.contains("panicked"))
        })
        .count() as u64
        + u64::from(!clean);
    let fin = Checkpoint::load(&ckpt)?.context("the learner left no checkpoint")?;
    tally(&mut report, &fin, &obs_now(&obs));
    compare_with_reference(&mut report, &fin, &obs);
    report.unrecovered = report
        .recovery
        .values()
        .map(|r| r.count - r.recovered)
        .sum();
    report.pass = report.acked_lost == 0
        && report.counted_twice == 0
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
    z.mode = Some(keyexprs::Mode::Client);
    z.to_cli()
}

/// A snapshot of what was observed (the lock held only for the copy).
struct ObsNow {
    acked: HashMap<(String, u64), u64>,
    max_policy_transitions: u64,
}

fn obs_now(obs: &Mutex<Observed>) -> ObsNow {
    let o = obs.lock().unwrap_or_else(|e| e.into_inner());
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

/// Transitions of `worker` the router has seen (the reference's count).
fn reference_of(obs: &Mutex<Observed>, worker: &str) -> u64 {
    let o = obs.lock().unwrap_or_else(|e| e.into_inner());
    o.reference
        .worker_transitions()
        .into_iter()
        .find(|(w, _)| w == worker)
        .map_or(0, |(_, t)| t)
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

/// The router's subscribers: transitions into the reference, acks, policies.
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
            let mut o = o.lock().unwrap_or_else(|e| e.into_inner());
            if matches!(
                o.reference.ingest(&bytes),
                Ok(learner::IngestOutcome::Folded { .. })
            ) {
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
                let mut o = o.lock().unwrap_or_else(|e| e.into_inner());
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
                let mut o = o.lock().unwrap_or_else(|e| e.into_inner());
                o.policy = (p.version, p.sim_transitions);
                o.max_policy_transitions = o.max_policy_transitions.max(p.sim_transitions);
            }
        })
        .await
        .map_err(anyhow::Error::from_boxed)?;
    Ok(vec![transitions, acks, policies])
}

/// Sends `n` hostile payloads and a few exact replays of earlier batches.
async fn flood(
    router: &zenoh::Session,
    keys: &FleetKeys,
    target: &Target,
    obs: &Mutex<Observed>,
    n: usize,
    rng: &mut ChaCha8Rng,
    report: &mut FaultReport,
) -> anyhow::Result<()> {
    let replays: Vec<Vec<u8>> = {
        let o = obs.lock().unwrap_or_else(|e| e.into_inner());
        o.recent.iter().rev().take(n / 10 + 1).cloned().collect()
    };
    for i in 0..n {
        let kind = Hostile::ALL[rng.random_range(0..Hostile::ALL.len())];
        let source = if i % 2 == 0 {
            Source::Sim
        } else {
            Source::Real
        };
        let key = keys.transitions(source, WORKERS[i % WORKERS.len()])?;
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

/// Compares the final checkpoint with every acknowledgement seen.
fn tally(report: &mut FaultReport, fin: &Checkpoint, now: &ObsNow) {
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
        .filter(|(w, _)| !WORKERS.contains(&w.as_str()))
        .map(|(_, &t)| t)
        .sum();
    report.rejected_in_checkpoint = fin.ingest.rejected.total();
}

/// Cell-wise excess of the final counts over the reference, and what the router saw that the
/// learner never folded.
fn compare_with_reference(report: &mut FaultReport, fin: &Checkpoint, obs: &Mutex<Observed>) {
    let o = obs.lock().unwrap_or_else(|e| e.into_inner());
    let r = o.reference.state();
    let excess = |a: &agents::CountTable, b: &agents::CountTable| -> f64 {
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
    println!("  learner panics             {}", r.learner_panics);
    println!("  hostile transitions folded {}", r.hostile_folded);
    println!("  unrecovered faults         {}", r.unrecovered);
    for (kind, rec) in &r.recovery {
        println!(
            "  {kind:<13} x{:<3} recovered {:<3} mean {:.2} s  max {:.2} s",
            rec.count, rec.recovered, rec.mean_s, rec.max_s
        );
    }
    println!(
        "  acked {}  final {}  unacked lost with killed workers {}  hostile {}  replays {}  rejected (checkpointed) {}",
        r.acked_transitions, r.final_transitions, r.unacked_lost, r.hostile_sent, r.replays_sent, r.rejected_in_checkpoint
    );
    println!("  {}", if r.pass { "PASS" } else { "FAIL" });
}
