//! The tap: the tap router's own subscribers, which feed the reference [`Tally`] with every
//! sender's payload routed to the learner and collect every acknowledgement, policy and
//! robot stats seen, and the questions the suite asks of what they collected.

use super::cluster::ROBOT;
use super::journal_files;
use super::tally::Tally;
use keyexprs::{decode, from_json, Ack, BridgeStats, FleetKeys, Policy, Role, SafetyState, Source};
use std::collections::{BTreeSet, HashMap, HashSet, VecDeque};
use std::path::Path;
use std::sync::{Arc, Mutex};
use std::time::Instant;
use zenoh::sample::Locality;

/// What the tap's subscribers collect.
#[derive(Default)]
pub(super) struct Observed {
    /// Every distinct batch the senders put on the wire.
    pub tally: Tally,
    /// Recent legitimate `(key, payload)`s, for replays.
    pub recent: VecDeque<(String, Vec<u8>)>,
    /// What the acknowledgements promise, per (sender, run).
    pub acked: HashMap<(String, u64), Promised>,
    /// Acknowledgements that were not durable (an `--ephemeral` learner's): they promise
    /// nothing, so they count toward nothing.
    pub acks_not_durable: u64,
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
    /// Records of the journal files that the independent reader could not read.
    pub journal_unreadable: u64,
    /// The robot's safety state in its latest stats.
    pub robot_safety: Option<SafetyState>,
    /// Times the journal's bound stopped the robot, in its latest stats.
    pub robot_full_stops: u64,
    /// While an e-stop is latched: since when a new robot transition is a move while
    /// latched.
    pub latched_since: Option<Instant>,
    /// New robot transitions seen while latched.
    pub estop_violations: u64,
}

/// The observations, locked (a panicked holder poisons nothing).
pub(super) fn lock(obs: &Mutex<Observed>) -> std::sync::MutexGuard<'_, Observed> {
    obs.lock().unwrap_or_else(|e| e.into_inner())
}

/// The batches of one run that acknowledgements promise, by identity (what each covers is
/// read from the tally, so a later learner's growing count cannot hide a batch an earlier
/// one acknowledged and lost). An ack covers the run's batches up to its
/// `highest_contiguous_seq`; the batches it is the first to cover are promised if it is
/// durable, and never promised if it is not (a sender drops what an `--ephemeral` learner
/// acknowledges, and a later durable ack covers them only as given up).
#[derive(Debug, Clone, Default)]
pub(super) struct Promised {
    /// The first seq no ack has covered yet.
    next: u64,
    /// Ranges `lo..=hi` first covered by a durable ack.
    ranges: Vec<(u64, u64)>,
}

impl Promised {
    /// Takes an ack of the run covering up to `seq`.
    fn cover(&mut self, seq: u64, durable: bool) {
        if seq < self.next {
            return;
        }
        if durable {
            match self.ranges.last_mut() {
                Some((_, hi)) if *hi + 1 == self.next => *hi = seq,
                _ => self.ranges.push((self.next, seq)),
            }
        }
        self.next = seq.saturating_add(1);
    }
}

impl Observed {
    /// How many runs of `worker` have been acknowledged.
    pub fn runs_of(&self, worker: &str) -> usize {
        self.acked.keys().filter(|(w, _)| w == worker).count()
    }

    /// Whether a durable ack promised a batch of `worker` that arrived after `mark`.
    pub fn acked_since(&self, worker: &str, mark: u64) -> bool {
        self.promised(worker)
            .any(|(run, lo, hi)| self.tally.arrived_between(worker, run, lo, hi, mark))
    }

    /// Transitions of `worker` durably acknowledged, over all its runs: those of the
    /// batches on the wire that its promised ranges hold.
    pub fn acked_of(&self, worker: &str) -> u64 {
        self.promised(worker)
            .map(|(run, lo, hi)| self.tally.between(worker, run, lo, hi))
            .sum()
    }

    /// Every sender a durable ack promised something to.
    pub fn promised_senders(&self) -> BTreeSet<&str> {
        self.acked
            .iter()
            .filter(|(_, p)| !p.ranges.is_empty())
            .map(|((w, _), _)| w.as_str())
            .collect()
    }

    /// `worker`'s promised ranges as `(run, lo, hi)`.
    fn promised<'a>(&'a self, worker: &'a str) -> impl Iterator<Item = (u64, u64, u64)> + 'a {
        self.acked
            .iter()
            .filter(move |((w, _), _)| w == worker)
            .flat_map(|((_, run), p)| p.ranges.iter().map(move |&(lo, hi)| (*run, lo, hi)))
    }
}

/// The largest sim_transitions of any policy seen.
pub(super) fn max_policy(obs: &Mutex<Observed>) -> u64 {
    lock(obs).max_policy_transitions
}

/// Each of `senders` with the tally's arrival mark now: [`acked_beyond`] then asks for a
/// durable ack of a batch each sent after this.
pub(super) fn tap_marks(
    obs: &Mutex<Observed>,
    senders: &[&'static str],
) -> Vec<(&'static str, u64)> {
    let mark = lock(obs).tally.mark();
    senders.iter().map(|&s| (s, mark)).collect()
}

/// Before a bridge restart (whatever the killed process had published has arrived): reads
/// the journal files it left, marks dead every bridge run seen so far or found in them (a
/// process killed before it published anything leaves its run in the journal only), and
/// returns the robot's arrival mark ([`tap_marks`]).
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
    Ok(tap_marks(obs, &[ROBOT]))
}

/// Whether every sender of `before` ([`tap_marks`]) has had a batch durably acknowledged
/// that the tap saw after its mark: the learner folds only what passed the tap, so
/// something sent since, and promised.
pub(super) fn acked_beyond(obs: &Mutex<Observed>, before: &[(&'static str, u64)]) -> bool {
    let o = lock(obs);
    before.iter().all(|&(s, mark)| o.acked_since(s, mark))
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

/// Reads the robot's journal files with the independent reader (changing nothing on disk):
/// every record goes into `journaled`; returns the transitions in the files.
pub(super) fn read_journal(obs: &Mutex<Observed>, dir: &Path) -> anyhow::Result<u64> {
    let files = journal_files::read(dir)?;
    let mut o = lock(obs);
    o.journal_unreadable = o.journal_unreadable.max(files.unreadable);
    o.journaled.extend(&files.records);
    Ok(files.records.values().sum())
}

/// The last `n` legitimate `(key, payload)`s the tap saw, newest first (for replays).
pub(super) fn recent(obs: &Mutex<Observed>, n: usize) -> Vec<(String, Vec<u8>)> {
    lock(obs).recent.iter().rev().take(n).cloned().collect()
}

/// The tap's subscribers: the senders' transitions into the tally, acks, policies, the
/// robot's stats.
pub(super) async fn subscribe(
    router: &zenoh::Session,
    keys: &FleetKeys,
    obs: &Arc<Mutex<Observed>>,
) -> anyhow::Result<Vec<zenoh::pubsub::Subscriber<()>>> {
    let transitions = tap(router, keys.all_transitions(), obs, |o, key, bytes| {
        let Some((worker, b)) = o.tally.see(key, &bytes) else {
            return;
        };
        if b.source == Source::Real && worker == ROBOT {
            o.journaled.insert((b.run, b.seq), b.transitions);
            if o.dead_robot_runs.contains(&b.run) {
                o.real_from_journal += b.transitions;
            } else if o.latched_since.is_some_and(|t| Instant::now() > t) {
                o.estop_violations += b.transitions;
            }
        }
        if o.recent.len() == 256 {
            o.recent.pop_front();
        }
        o.recent.push_back((key.to_owned(), bytes));
    })
    .await?;
    let acks = tap(router, keys.all_acks(), obs, |o, _, bytes| {
        let Ok(ack) = decode::<Ack>(&bytes) else {
            return;
        };
        if !ack.durable {
            o.acks_not_durable += 1;
        }
        for r in ack.runs {
            o.acked
                .entry((ack.worker_id.clone(), r.run_id))
                .or_default()
                .cover(r.highest_contiguous_seq, ack.durable);
        }
    })
    .await?;
    let policies = tap(router, keys.policy(), obs, |o, _, bytes| {
        if let Ok(p) = decode::<Policy>(&bytes) {
            o.max_policy_transitions = o.max_policy_transitions.max(p.sim_transitions);
        }
    })
    .await?;
    let robot = tap(
        router,
        keys.stats(Role::Robot, ROBOT)?,
        obs,
        |o, _, bytes| {
            if let Ok(s) = from_json::<BridgeStats>(&bytes) {
                o.robot_safety = Some(s.safety);
                o.robot_full_stops = s.journal.full_stops;
            }
        },
    )
    .await?;
    Ok(vec![transitions, acks, policies, robot])
}

/// A subscriber on `key` that hands the key and payload of every sample from another
/// session (never the suite's own puts: the hostile payloads and replays) to `on_payload`
/// with the observations locked.
async fn tap(
    router: &zenoh::Session,
    key: String,
    obs: &Arc<Mutex<Observed>>,
    on_payload: impl Fn(&mut Observed, &str, Vec<u8>) + Send + Sync + 'static,
) -> anyhow::Result<zenoh::pubsub::Subscriber<()>> {
    let obs = obs.clone();
    router
        .declare_subscriber(key)
        .allowed_origin(Locality::Remote)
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

#[cfg(test)]
mod tests {
    use super::Promised;

    #[test]
    fn only_what_a_durable_ack_covers_first_is_promised() {
        let mut p = Promised::default();
        p.cover(3, true);
        p.cover(2, true);
        p.cover(6, false);
        p.cover(9, true);
        p.cover(12, true);
        assert_eq!(p.ranges, vec![(0, 3), (7, 12)]);
    }
}
