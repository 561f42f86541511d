//! The schedule of faults: rounds of every kind once, in a seeded random order, each
//! injected at a random time and timed until the cluster shows it recovered.

use super::cluster::{Cluster, Nodes, CUT_OFF, ROBOT, SENDERS, WORKERS};
use super::flood::{flood, Target};
use super::report::FaultReport;
use super::tap::{
    acked_beyond, journal_bytes, lock, max_policy, recent, robot_killed, tap_marks, Observed,
};
use super::FaultArgs;
use crate::relay::Relay;
use keyexprs::FleetKeys;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::sync::Mutex;
use std::time::{Duration, Instant};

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
    /// SIGKILL the learner, run one without a checkpoint (`--ephemeral`: its acks are not
    /// durable) for a while, SIGKILL it, restart the durable one from its checkpoint.
    LearnerWithoutCheckpoint,
    /// SIGKILL the learner, damage its newest snapshot, restart it: it must resume from
    /// the previous generation and the logs after it.
    CorruptCheckpoint,
    /// Engage the e-stop, SIGKILL the bridge, restart it: it must stay vented (latched)
    /// until the release.
    EstopAcrossRestart,
    /// SIGKILL the learner, then the bridge while the learner is down; restart the bridge,
    /// then the learner.
    KillBridgeInLearnerOutage,
    /// Run a learner without a checkpoint (nothing leaves the journal) and restart the
    /// bridge with a small journal bound: the robot must stop taking samples at the bound
    /// and lose nothing; bring the durable learner back.
    JournalFull,
}

impl Fault {
    /// Every kind: one round of the schedule.
    pub const ALL: [Fault; 12] = [
        Fault::KillLearner,
        Fault::KillWorker,
        Fault::KillBridge,
        Fault::KillBridgeCut,
        Fault::KillRouter,
        Fault::Cut,
        Fault::Flood,
        Fault::LearnerWithoutCheckpoint,
        Fault::CorruptCheckpoint,
        Fault::EstopAcrossRestart,
        Fault::KillBridgeInLearnerOutage,
        Fault::JournalFull,
    ];

    /// The kind named `name` ([`Fault::name`]).
    pub fn parse(name: &str) -> Result<Fault, String> {
        Fault::ALL
            .into_iter()
            .find(|f| f.name() == name)
            .ok_or_else(|| {
                let names: Vec<_> = Fault::ALL.iter().map(|f| f.name()).collect();
                format!("no fault kind {name:?}; the kinds: {}", names.join(", "))
            })
    }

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
            Fault::LearnerWithoutCheckpoint => "learner_without_checkpoint",
            Fault::CorruptCheckpoint => "corrupt_checkpoint",
            Fault::EstopAcrossRestart => "estop_across_restart",
            Fault::KillBridgeInLearnerOutage => "kill_bridge_in_learner_outage",
            Fault::JournalFull => "journal_full",
        }
    }
}

/// What the faults act on and are observed through.
pub(super) struct Rig<'a> {
    pub cluster: &'a mut Cluster,
    pub nodes: &'a mut Nodes,
    pub proxy: &'a Relay,
    pub obs: &'a Mutex<Observed>,
    /// The tap router's session (floods are sent from it).
    pub router: &'a zenoh::Session,
    pub keys: &'a FleetKeys,
    pub target: &'a Target,
}

/// Injects faults in whole rounds until `args.duration` seconds have passed; records each
/// one's recovery and the duration in `report`.
pub(super) async fn run_schedule(
    rig: Rig<'_>,
    args: &FaultArgs,
    within: Duration,
    report: &mut FaultReport,
) -> anyhow::Result<()> {
    let Rig {
        cluster,
        nodes,
        proxy,
        obs,
        router,
        keys,
        target,
    } = rig;
    let mut rng = ChaCha8Rng::seed_from_u64(args.seed);
    let pause = |rng: &mut ChaCha8Rng, ms: std::ops::Range<u64>| {
        Duration::from_millis(rng.random_range(ms))
    };
    let mut round: Vec<Fault> = Vec::new();
    let started = Instant::now();
    let bar = indicatif::ProgressBar::new(args.duration.ceil() as u64);
    let kinds = args.kinds();
    while started.elapsed().as_secs_f64() < args.duration || !round.is_empty() {
        bar.set_position(started.elapsed().as_secs());
        if round.is_empty() {
            round = kinds.clone();
            round.shuffle(&mut rng);
        }
        let fault = round.pop().expect("a round is never empty");
        tokio::time::sleep(pause(&mut rng, 300..1500)).await;
        let t0;
        let ok = match fault {
            Fault::KillLearner => {
                nodes.learner.kill();
                tokio::time::sleep(pause(&mut rng, 200..2000)).await;
                // Back: a policy resting on more than any the killed process published (the
                // tap's own count would also hold sim batches that only an ephemeral learner
                // acknowledged, which no learner gets again).
                let before = max_policy(obs);
                nodes.learner = cluster.spawn("learner")?;
                t0 = Instant::now();
                wait_until(within, || max_policy(obs) > before).await
            }
            Fault::LearnerWithoutCheckpoint | Fault::CorruptCheckpoint => {
                nodes.learner.kill();
                if fault == Fault::LearnerWithoutCheckpoint {
                    let mut ephemeral = cluster.spawn_ephemeral_learner()?;
                    tokio::time::sleep(pause(&mut rng, 2000..4000)).await;
                    ephemeral.kill();
                } else {
                    damage(&cluster.checkpoint(), &mut rng)?;
                }
                tokio::time::sleep(pause(&mut rng, 200..1000)).await;
                let before = max_policy(obs);
                nodes.learner = cluster.spawn("learner")?;
                t0 = Instant::now();
                wait_until(within, || max_policy(obs) > before).await
            }
            Fault::KillBridgeInLearnerOutage => {
                nodes.learner.kill();
                tokio::time::sleep(pause(&mut rng, 200..1000)).await;
                let before = max_policy(obs);
                if let Some(b) = nodes.senders.get_mut(ROBOT) {
                    b.kill();
                }
                tokio::time::sleep(pause(&mut rng, 200..1000)).await;
                let robot = robot_killed(obs, &cluster.journal())?;
                nodes.senders.insert(ROBOT, cluster.spawn(ROBOT)?);
                // The bridge runs on its journal with no learner to acknowledge anything.
                tokio::time::sleep(pause(&mut rng, 1000..3000)).await;
                nodes.learner = cluster.spawn("learner")?;
                t0 = Instant::now();
                wait_until(within, || {
                    acked_beyond(obs, &robot) && max_policy(obs) > before
                })
                .await
            }
            Fault::EstopAcrossRestart => {
                let (ok, t) = estop_across_restart(cluster, nodes, obs, within, &mut rng).await?;
                t0 = t;
                ok
            }
            Fault::JournalFull => {
                let (ok, t) = journal_full(cluster, nodes, obs, within, &mut rng).await?;
                t0 = t;
                ok
            }
            Fault::KillWorker => {
                let id = WORKERS[rng.random_range(0..WORKERS.len())];
                if let Some(w) = nodes.senders.get_mut(id) {
                    w.kill();
                }
                tokio::time::sleep(pause(&mut rng, 100..1000)).await;
                let runs_before = lock(obs).runs_of(id);
                nodes.senders.insert(id, cluster.spawn(id)?);
                t0 = Instant::now();
                wait_until(within, || lock(obs).runs_of(id) > runs_before).await
            }
            Fault::KillBridge | Fault::KillBridgeCut => {
                let cut = fault == Fault::KillBridgeCut;
                if cut {
                    let journaled = journal_bytes(&cluster.journal());
                    proxy.cut();
                    // Longer than a motion primitive, and (bounded) until the journal has
                    // grown: the robot journals at least one transition nobody else has.
                    tokio::time::sleep(pause(&mut rng, 2500..4000)).await;
                    let grew = || journal_bytes(&cluster.journal()) > journaled;
                    let _ = wait_until(Duration::from_secs(10), grew).await;
                }
                if let Some(b) = nodes.senders.get_mut(ROBOT) {
                    b.kill();
                }
                if cut {
                    proxy.restore();
                }
                tokio::time::sleep(pause(&mut rng, 200..2000)).await;
                let before = robot_killed(obs, &cluster.journal())?;
                nodes.senders.insert(ROBOT, cluster.spawn(ROBOT)?);
                t0 = Instant::now();
                wait_until(within, || acked_beyond(obs, &before)).await
            }
            Fault::KillRouter => {
                nodes.edge.kill();
                tokio::time::sleep(pause(&mut rng, 200..2000)).await;
                let before = tap_marks(obs, &SENDERS);
                t0 = Instant::now();
                nodes.edge = cluster.start_router(within).await?;
                wait_until(within.saturating_sub(t0.elapsed()), || {
                    acked_beyond(obs, &before)
                })
                .await
            }
            Fault::Cut => {
                proxy.cut();
                tokio::time::sleep(pause(&mut rng, 1000..4000)).await;
                // Everything the cut-off senders got through before the cut: only
                // transitions sent after the restore can be acknowledged beyond it.
                let before = tap_marks(obs, &CUT_OFF);
                proxy.restore();
                t0 = Instant::now();
                wait_until(within, || acked_beyond(obs, &before)).await
            }
            Fault::Flood => {
                let before = max_policy(obs);
                let replays = recent(obs, args.flood / 10 + 1);
                flood(router, keys, target, replays, args.flood, &mut rng, report).await?;
                // The learner takes its samples in arrival order: a durable ack of a batch
                // each sender sent after the flood means it has worked through the flood
                // (and the replays, last) and every sender still gets through.
                let after = tap_marks(obs, &SENDERS);
                t0 = Instant::now();
                wait_until(within, || {
                    max_policy(obs) > before && acked_beyond(obs, &after)
                })
                .await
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
    Ok(())
}

/// Engages the e-stop, SIGKILLs and restarts the bridge, checks (for one motion primitive
/// and more) that the new process reports the latch and that no new robot transition
/// appears, then releases it. `Ok((recovered, t0))`: whether a transition made after the
/// release was acknowledged in time, timed from the release.
async fn estop_across_restart(
    cluster: &mut Cluster,
    nodes: &mut Nodes,
    obs: &Mutex<Observed>,
    within: Duration,
    rng: &mut ChaCha8Rng,
) -> anyhow::Result<(anyhow::Result<()>, Instant)> {
    let engaged = cluster.estop(true).await;
    if engaged.is_err() {
        return Ok((engaged, Instant::now()));
    }
    // The primitive the e-stop cut short may still be published: moves count from 500 ms on.
    lock(obs).latched_since = Some(Instant::now() + Duration::from_millis(500));
    tokio::time::sleep(Duration::from_millis(rng.random_range(500..1500))).await;
    if let Some(b) = nodes.senders.get_mut(ROBOT) {
        b.kill();
    }
    robot_killed(obs, &cluster.journal())?;
    lock(obs).robot_safety = None;
    nodes.senders.insert(ROBOT, cluster.spawn(ROBOT)?);
    let latched = wait_until(within, || {
        lock(obs).robot_safety == Some(keyexprs::SafetyState::EstopLatched)
    })
    .await;
    // Longer than a primitive: a bridge that forgot the latch would have moved by now.
    tokio::time::sleep(Duration::from_millis(2500)).await;
    lock(obs).latched_since = None;
    let before = tap_marks(obs, &[ROBOT]);
    let released = cluster.estop(false).await;
    let t0 = Instant::now();
    if let Err(e) = latched.and(released) {
        return Ok((Err(e), t0));
    }
    Ok((wait_until(within, || acked_beyond(obs, &before)).await, t0))
}

/// Replaces the learner by one without a checkpoint (its policies keep the robot acting,
/// its acknowledgements are not durable, so nothing leaves the journal), restarts the
/// bridge with an 8 KiB journal bound (the least it accepts) and a robot ten times faster than real time, waits
/// until the bound stops the robot, then brings the durable learner back.
/// `Ok((recovered, t0))`: whether a transition made after that was acknowledged in time,
/// timed from the learner's restart. The next bridge restart goes back to the default
/// config.
async fn journal_full(
    cluster: &mut Cluster,
    nodes: &mut Nodes,
    obs: &Mutex<Observed>,
    within: Duration,
    rng: &mut ChaCha8Rng,
) -> anyhow::Result<(anyhow::Result<()>, Instant)> {
    nodes.learner.kill();
    let mut ephemeral = cluster.spawn_ephemeral_learner()?;
    tokio::time::sleep(Duration::from_millis(rng.random_range(200..1000))).await;
    if let Some(b) = nodes.senders.get_mut(ROBOT) {
        b.kill();
    }
    robot_killed(obs, &cluster.journal())?;
    let config = cluster.dir.join("pi-journal-full.json");
    // A policy's age runs in the robot's time: ten times faster here.
    let full = serde_json::json!({
        "policy_max_age_s": 60.0,
        "journal": { "max_bytes": 8192, "segment_bytes": 1024 },
        "hardware": { "virtual": { "speedup": 10.0 } },
    });
    std::fs::write(&config, serde_json::to_vec(&full)?)?;
    lock(obs).robot_full_stops = 0;
    nodes
        .senders
        .insert(ROBOT, cluster.spawn_bridge_with(&config)?);
    let reached = wait_until(within * 2, || lock(obs).robot_full_stops > 0).await;
    ephemeral.kill();
    let before = tap_marks(obs, &[ROBOT]);
    nodes.learner = cluster.spawn("learner")?;
    let t0 = Instant::now();
    if let Err(e) = reached {
        return Ok((
            Err(e.context("the journal's bound never stopped the robot")),
            t0,
        ));
    }
    Ok((wait_until(within, || acked_beyond(obs, &before)).await, t0))
}

/// Damages the learner's newest snapshot at `path`: a run of bytes inside its body is
/// overwritten (its CRC no longer matches).
fn damage(path: &std::path::Path, rng: &mut ChaCha8Rng) -> anyhow::Result<()> {
    let mut bytes = std::fs::read(path)?;
    anyhow::ensure!(
        bytes.len() > 64,
        "{} is too short to damage",
        path.display()
    );
    let at = rng.random_range(16..bytes.len() - 32);
    for b in &mut bytes[at..at + 32] {
        *b ^= 0x5a;
    }
    std::fs::write(path, bytes)?;
    Ok(())
}

/// Polls `ok` every 20 ms for at most `limit`.
pub(super) async fn wait_until(limit: Duration, ok: impl Fn() -> bool) -> anyhow::Result<()> {
    let deadline = Instant::now() + limit;
    while !ok() {
        anyhow::ensure!(Instant::now() < deadline, "not within {limit:?}");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    Ok(())
}
