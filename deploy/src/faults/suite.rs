//! The schedule of faults: rounds of every kind once, in a seeded random order, each
//! injected at a random time and timed until the cluster shows it recovered.

use super::cluster::{Cluster, Nodes, CUT_OFF, ROBOT, SENDERS, WORKERS};
use super::flood::{flood, Target};
use super::proxy::Proxy;
use super::report::FaultReport;
use super::tap::{
    acked_beyond, journal_bytes, lock, obs_now, recent, robot_killed, runs_of, tap_counts, Observed,
};
use super::FaultArgs;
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

/// What the faults act on and are observed through.
pub(super) struct Rig<'a> {
    pub cluster: &'a mut Cluster,
    pub nodes: &'a mut Nodes,
    pub proxy: &'a Proxy,
    pub obs: &'a Mutex<Observed>,
    /// The tap router's session (floods are sent from it).
    pub router: &'a zenoh::Session,
    pub keys: &'a FleetKeys,
    pub target: &'a Target,
}

/// Injects faults for `args.duration` seconds; records each one's recovery and the duration
/// in `report`.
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
                nodes.learner.kill();
                tokio::time::sleep(pause(&mut rng, 200..2000)).await;
                // Caught up: a policy resting on more than the tap had seen at the restart.
                let before = lock(obs).reference.state().sim_transitions;
                nodes.learner = cluster.spawn("learner")?;
                t0 = Instant::now();
                wait_until(within, || obs_now(obs).max_policy_transitions > before).await
            }
            Fault::KillWorker => {
                let id = WORKERS[rng.random_range(0..WORKERS.len())];
                if let Some(w) = nodes.senders.get_mut(id) {
                    w.kill();
                }
                tokio::time::sleep(pause(&mut rng, 100..1000)).await;
                let runs_before = runs_of(&obs_now(obs).acked, id);
                nodes.senders.insert(id, cluster.spawn(id)?);
                t0 = Instant::now();
                wait_until(within, || runs_of(&obs_now(obs).acked, id) > runs_before).await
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
                let before = tap_counts(obs, &SENDERS);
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
                let before = tap_counts(obs, &CUT_OFF);
                proxy.restore();
                t0 = Instant::now();
                wait_until(within, || acked_beyond(obs, &before)).await
            }
            Fault::Flood => {
                let before = obs_now(obs).max_policy_transitions;
                let replays = recent(obs, args.flood / 10 + 1);
                flood(router, keys, target, replays, args.flood, &mut rng, report).await?;
                t0 = Instant::now();
                wait_until(within, || obs_now(obs).max_policy_transitions > before).await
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

/// Polls `ok` every 20 ms for at most `limit`.
pub(super) async fn wait_until(limit: Duration, ok: impl Fn() -> bool) -> anyhow::Result<()> {
    let deadline = Instant::now() + limit;
    while !ok() {
        anyhow::ensure!(Instant::now() < deadline, "not within {limit:?}");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    Ok(())
}
