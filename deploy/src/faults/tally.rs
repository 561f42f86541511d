//! The suite's reference: a minimal tally of what the fleet's senders put on the wire, kept
//! without any of the learner's code (no `Ingestor`, no ledger, no count table).
//!
//! The tap router's subscriber sees every sample routed to the learner. It hands the tally
//! only samples that came from *other* sessions (the senders'); the suite's own hostile
//! payloads and replays, put from the tap router's session, never reach it. A legitimate
//! sender only sends valid batches, so the tally checks no more than the identity a batch
//! carries: the sender its key names (`transitions/<sim|real>/<id>`) and the batch's
//! `(run, seq)`. Each distinct `(worker, run, seq)` is counted once, with its transitions,
//! and each of those transitions adds one to its cell `(source, state, action, outcome)`.
//!
//! What the learner folds is a subset of what the tally holds (the learner sits behind the
//! tap): any cell or sender where the learner's final counts exceed the tally's was counted
//! twice.

use keyexprs::{decode, FleetKeys, Source, TransitionBatch};
use std::collections::{BTreeMap, HashMap};

/// One cell of a count table: `(source, state, action, outcome)`.
pub(super) type Cell = (Source, u32, u16, u16);

/// A batch the tally counted for the first time.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) struct NewBatch {
    pub source: Source,
    pub run: u64,
    pub seq: u64,
    pub transitions: u64,
}

/// One distinct batch as the tally saw it.
#[derive(Debug, Clone, Copy)]
struct Seen {
    transitions: u64,
    /// Its place in the order of first arrival.
    arrival: u64,
}

/// Distinct batches per sender, and their transitions per cell.
#[derive(Debug, Default)]
pub(super) struct Tally {
    /// Each distinct batch, by worker, run and seq.
    batches: HashMap<String, HashMap<u64, BTreeMap<u64, Seen>>>,
    /// Distinct batches counted so far: the next one's arrival number.
    arrivals: u64,
    /// Transitions per cell, over the distinct batches.
    cells: HashMap<Cell, u64>,
    /// Samples that did not decode or whose batch names another sender than its key.
    pub unreadable: u64,
}

impl Tally {
    /// Counts the sample `payload` put on `key`; `Some` when it is a batch not seen before.
    pub fn see(&mut self, key: &str, payload: &[u8]) -> Option<(String, NewBatch)> {
        let (source, worker) = match FleetKeys::transitions_sender(key) {
            Some((_, source, worker)) => (source, worker),
            None => {
                self.unreadable += 1;
                return None;
            }
        };
        let batch = match decode::<TransitionBatch>(payload) {
            Ok(b) if b.source == source && b.worker_id == worker => b,
            _ => {
                self.unreadable += 1;
                return None;
            }
        };
        let run = self
            .batches
            .entry(worker.to_owned())
            .or_default()
            .entry(batch.run_id)
            .or_default();
        if run.contains_key(&batch.seq) {
            return None;
        }
        let transitions = batch.transitions.len() as u64;
        let arrival = self.arrivals;
        run.insert(
            batch.seq,
            Seen {
                transitions,
                arrival,
            },
        );
        self.arrivals += 1;
        for t in batch.transitions.iter() {
            *self
                .cells
                .entry((source, t.state, t.action, t.outcome))
                .or_default() += 1;
        }
        Some((
            worker.to_owned(),
            NewBatch {
                source,
                run: batch.run_id,
                seq: batch.seq,
                transitions,
            },
        ))
    }

    /// Transitions of `sender`.
    pub fn of(&self, sender: &str) -> u64 {
        self.batches.get(sender).map_or(0, |runs| {
            runs.values()
                .flat_map(|r| r.values())
                .map(|b| b.transitions)
                .sum()
        })
    }

    /// Transitions of every sender.
    pub fn total(&self) -> u64 {
        self.batches.keys().map(|w| self.of(w)).sum()
    }

    /// Transitions of `sender`'s batches of `run` numbered `lo..=hi`.
    pub fn between(&self, sender: &str, run: u64, lo: u64, hi: u64) -> u64 {
        self.batches_between(sender, run, lo, hi)
            .map(|b| b.transitions)
            .sum()
    }

    /// Whether one of `sender`'s batches of `run` numbered `lo..=hi` arrived after `mark`.
    pub fn arrived_between(&self, sender: &str, run: u64, lo: u64, hi: u64, mark: u64) -> bool {
        self.batches_between(sender, run, lo, hi)
            .any(|b| b.arrival >= mark)
    }

    /// The arrival number of the next batch: batches counted from now on have this one or
    /// a later one.
    pub fn mark(&self) -> u64 {
        self.arrivals
    }

    fn batches_between(
        &self,
        sender: &str,
        run: u64,
        lo: u64,
        hi: u64,
    ) -> impl Iterator<Item = &Seen> {
        self.batches
            .get(sender)
            .and_then(|runs| runs.get(&run))
            .into_iter()
            .flat_map(move |r| r.range(lo..=hi).map(|(_, b)| b))
    }

    /// Transitions in `cell`.
    pub fn cell(&self, cell: &Cell) -> u64 {
        self.cells.get(cell).copied().unwrap_or(0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use agents::model::Transition;
    use keyexprs::{encode, BatchStamp, PackedTransitions};

    fn batch(source: Source, worker: &str, run: u64, seq: u64, n: u32) -> Vec<u8> {
        let ts: Vec<Transition> = (0..n)
            .map(|i| Transition {
                state: i % 2,
                action: 1,
                outcome: 2,
                reward: 0.0,
                displacement: None,
            })
            .collect();
        let stamp = BatchStamp {
            fleet: "f".into(),
            env_hash: 1,
            source,
            worker_id: worker.into(),
            run_id: run,
        };
        encode(&stamp.batch(seq, seq, 0, PackedTransitions::from_transitions(&ts))).unwrap()
    }

    #[test]
    fn each_batch_counts_once_and_only_on_its_own_key() {
        let keys = FleetKeys::new("f").unwrap();
        let w0 = keys.transitions(Source::Sim, "w0").unwrap();
        let pi = keys.transitions(Source::Real, "pi").unwrap();
        let mut t = Tally::default();
        assert!(t.see(&w0, &batch(Source::Sim, "w0", 7, 0, 3)).is_some());
        // A resend of the same (worker, run, seq) adds nothing.
        assert!(t.see(&w0, &batch(Source::Sim, "w0", 7, 0, 3)).is_none());
        assert!(t.see(&w0, &batch(Source::Sim, "w0", 7, 1, 2)).is_some());
        assert!(t.see(&pi, &batch(Source::Real, "pi", 7, 0, 4)).is_some());
        // A batch naming another sender than its key, or garbage: unreadable.
        assert!(t.see(&w0, &batch(Source::Real, "w0", 8, 0, 9)).is_none());
        assert!(t.see(&w0, &batch(Source::Sim, "pi", 8, 0, 9)).is_none());
        assert!(t.see(&w0, b"junk").is_none());
        assert_eq!(t.unreadable, 3);
        assert_eq!((t.of("w0"), t.of("pi"), t.total()), (5, 4, 9));
        let between = |run, lo, hi| t.between("w0", run, lo, hi);
        assert_eq!(
            (between(7, 0, 0), between(7, 0, 1), between(7, 1, 9)),
            (3, 5, 2)
        );
        assert_eq!(between(8, 0, 1), 0);
        // Arrival order: w0's (7, 0), (7, 1), then pi's (7, 0).
        assert_eq!(t.mark(), 3);
        assert!(t.arrived_between("w0", 7, 0, 9, 1) && !t.arrived_between("w0", 7, 0, 9, 2));
        assert_eq!(t.cell(&(Source::Sim, 0, 1, 2)), 3);
        assert_eq!(t.cell(&(Source::Sim, 1, 1, 2)), 2);
        assert_eq!(t.cell(&(Source::Real, 0, 1, 2)), 2);
    }
}
