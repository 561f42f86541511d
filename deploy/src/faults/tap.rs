//! The tap: the tap router's own subscribers, which feed a reference [`Ingestor`] with every
//! payload routed to the learner and collect every acknowledgement and policy seen, and the
//! questions the suite asks of what they collected.

use super::cluster::ROBOT;
use super::flood::Target;
use anyhow::Context;
use keyexprs::{decode, Ack, FleetKeys, Policy, Source, TransitionBatch};
use learner::{IngestConfig, IngestOutcome, Ingestor};
use robot_bridge::config::JournalConfig;
use robot_bridge::journal::Journal;
use std::collections::{HashMap, HashSet, VecDeque};
use std::path::Path;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// What the tap's subscribers collect.
pub(super) struct Observed {
    pub reference: Ingestor,
    /// Recent legitimate `(key, payload)`s, for replays.
    pub recent: VecDeque<(String, Vec<u8>)>,
    /// Highest acknowledged transitions per (sender, run).
    pub acked: HashMap<(String, u64), u64>,
    /// Largest sim_transitions of any policy.
    pub max_policy_transitions: u64,
    /// Run ids of bridge processes since killed.
    pub dead_robot_runs: HashSet<u64>,
    /// Real transitions first seen from a killed bridge process's run: a later process
    /// resent them from the journal.
    pub real_from_journal: u64,
    /// Transitions of every robot batch known journaled, by (run, seq): seen on the wire
    /// (the bridge journals a batch before it publishes it) or read from the journal files.
    pub journaled: HashMap<(u64, u64), u64>,
}

impl Observed {
    /// Nothing observed yet; the reference ingests for `target`.
    pub fn new(target: &Target) -> Self {
        Observed {
            reference: Ingestor::new(IngestConfig {
                fleet: target.fleet.clone(),
                env_hash: target.env_hash,
                spec: target.spec,
            }),
            recent: VecDeque::new(),
            acked: HashMap::new(),
            max_policy_transitions: 0,
            dead_robot_runs: HashSet::new(),
            real_from_journal: 0,
            journaled: HashMap::new(),
        }
    }
}

/// The observations, locked (a panicked holder poisons nothing).
pub(super) fn lock(obs: &Mutex<Observed>) -> std::sync::MutexGuard<'_, Observed> {
    obs.lock().unwrap_or_else(|e| e.into_inner())
}

/// A snapshot of what was observed (the lock held only for the copy).
pub(super) struct ObsNow {
    pub acked: HashMap<(String, u64), u64>,
    pub max_policy_transitions: u64,
}

/// A snapshot of the acknowledgements and the largest policy seen.
pub(super) fn obs_now(obs: &Mutex<Observed>) -> ObsNow {
    let o = lock(obs);
    ObsNow {
        acked: o.acked.clone(),
        max_policy_transitions: o.max_policy_transitions,
    }
}

/// How many runs of `worker` have been acknowledged.
pub(super) fn runs_of(acked: &HashMap<(String, u64), u64>, worker: &str) -> usize {
    acked.keys().filter(|(w, _)| w == worker).count()
}

/// Transitions of `worker` acknowledged, over all its runs.
fn acked_of(acked: &HashMap<(String, u64), u64>, worker: &str) -> u64 {
    acked
        .iter()
        .filter(|((w, _), _)| w == worker)
        .map(|(_, &t)| t)
        .sum()
}

/// Transitions of each of `senders` the tap has seen (the reference's counts).
pub(super) fn tap_counts(
    obs: &Mutex<Observed>,
    senders: &[&'static str],
) -> Vec<(&'static str, u64)> {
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

/// Before a bridge restart (whatever the killed process had published has arrived): reads
/// the journal files it left, marks dead every bridge run seen so far or found in them (a
/// process killed before it published anything leaves its run in the journal only), and
/// returns the tap's count of the robot's transitions.
pub(super) fn robot_killed(
    obs: &Mutex<Observed>,
    journal: &Path,
) -> anyhow::Result<Vec<(&'static str, u64)>> {
    read_journal(obs, journal)?;
    {
        let mut o = lock(obs);
        // `journaled` holds every robot batch seen on the wire or read from the files.
        let runs: Vec<u64> = o.journaled.keys().map(|&(run, _)| run).collect();
        o.dead_robot_runs.extend(runs);
    }
    Ok(tap_counts(obs, &[ROBOT]))
}

/// Whether every sender has had more transitions acknowledged than the tap had seen from it
/// at `before`: the learner folds only what passed the tap, so something sent since.
pub(super) fn acked_beyond(obs: &Mutex<Observed>, before: &[(&'static str, u64)]) -> bool {
    let now = obs_now(obs);
    before.iter().all(|&(s, b)| acked_of(&now.acked, s) > b)
}

/// The bytes of the journal's files in `dir`, read from their metadata only (safe while
/// the bridge writes them): it grows with every record appended.
pub(super) fn journal_bytes(dir: &Path) -> u64 {
    std::fs::read_dir(dir)
        .map(|entries| {
            entries
                .filter_map(|e| e.ok()?.metadata().ok())
                .map(|m| m.len())
                .sum()
        })
        .unwrap_or(0)
}

/// Reads the robot's journal files (the bridge is not running): every record goes into
/// `journaled`; returns the transitions in them.
pub(super) fn read_journal(obs: &Mutex<Observed>, dir: &Path) -> anyhow::Result<u64> {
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

/// The last `n` legitimate `(key, payload)`s the tap saw, newest first (for replays).
pub(super) fn recent(obs: &Mutex<Observed>, n: usize) -> Vec<(String, Vec<u8>)> {
    lock(obs).recent.iter().rev().take(n).cloned().collect()
}

/// The tap's subscribers: transitions into the reference, acks, policies.
pub(super) async fn subscribe(
    router: &zenoh::Session,
    keys: &FleetKeys,
    obs: &Arc<Mutex<Observed>>,
) -> anyhow::Result<Vec<zenoh::pubsub::Subscriber<()>>> {
    let transitions = tap(router, keys.all_transitions(), obs, |o, key, bytes| {
        if let Ok(IngestOutcome::Folded {
            source,
            transitions,
        }) = o.reference.ingest(key, &bytes)
        {
            let robot_batch = match decode::<TransitionBatch>(&bytes) {
                Ok(b) if source == Source::Real && b.worker_id == ROBOT => Some((b.run_id, b.seq)),
                _ => None,
            };
            if let Some((run, seq)) = robot_batch {
                o.journaled.insert((run, seq), transitions as u64);
                if o.dead_robot_runs.contains(&run) {
                    o.real_from_journal += transitions as u64;
                }
            }
            if o.recent.len() == 256 {
                o.recent.pop_front();
            }
            o.recent.push_back((key.to_owned(), bytes));
        }
    })
    .await?;
    let acks = tap(router, keys.all_acks(), obs, |o, _, bytes| {
        if let Ok(ack) = decode::<Ack>(&bytes) {
            for r in ack.runs {
                let e = o
                    .acked
                    .entry((ack.worker_id.clone(), r.run_id))
                    .or_default();
                *e = (*e).max(r.transitions);
            }
        }
    })
    .await?;
    let policies = tap(router, keys.policy(), obs, |o, _, bytes| {
        if let Ok(p) = decode::<Policy>(&bytes) {
            o.max_policy_transitions = o.max_policy_transitions.max(p.sim_transitions);
        }
    })
    .await?;
    Ok(vec![transitions, acks, policies])
}

/// A subscriber on `key` that hands every sample's key and payload to `on_payload` with the
/// observations locked.
async fn tap(
    router: &zenoh::Session,
    key: String,
    obs: &Arc<Mutex<Observed>>,
    on_payload: impl Fn(&mut Observed, &str, Vec<u8>) + Send + Sync + 'static,
) -> anyhow::Result<zenoh::pubsub::Subscriber<()>> {
    let obs = obs.clone();
    router
        .declare_subscriber(key)
        .callback(move |s| {
            on_payload(
                &mut lock(&obs),
                s.key_expr().as_str(),
                s.payload().to_bytes().into_owned(),
            )
        })
        .await
        .map_err(anyhow::Error::from_boxed)
}
