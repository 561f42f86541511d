//! One worker's bookkeeping, bounded whatever the worker sends: the ledgers of its runs and
//! its policy lag.
//!
//! A worker keeps at most [`MAX_OPEN_RUNS`] open ledgers. A batch of yet another run retires
//! the least recently folded open run that has no gap (nothing in its `ahead`): its ledger
//! shrinks to its settled mark, which still tells a resent batch (`seq` below the mark: a
//! duplicate) from a new one (`seq` at or past it: the run is reopened and the batch folded).
//! Retiring a gap-free run never loses or double-counts a batch. Runs with gaps are never
//! retired: when every open run has one, a batch of a new run is refused (counted as
//! `run_cap`) and not acknowledged, so its sender holds it and sends it again once the gaps
//! close. An ack lists the open runs, and a retired one only once after it retires and
//! again whenever a batch of it is resent. At most [`MAX_RETIRED_RUNS`] retired marks are remembered; past that the oldest is
//! forgotten (counted). A forgotten run's resent batches would fold again, so the bound sits
//! far above what a legitimate sender holds: a sim worker has one run per process, and a
//! robot bridge one per start.
//!
//! Out-of-order batch numbers are bounded per worker too ([`MAX_AHEAD_PER_WORKER`]): a
//! batch that would add one past the bound is refused (`run_cap`). A batch that closes a
//! run's first gap adds none, so a sender resending in order always gets through.

use super::ledger::{Admission, RunLedger};
use keyexprs::{RunAck, Source};
use serde::{Deserialize, Serialize};
use std::collections::{HashMap, VecDeque};

/// Open run ledgers per worker.
pub const MAX_OPEN_RUNS: usize = 8;
/// Retired runs' settled marks remembered per worker.
pub const MAX_RETIRED_RUNS: usize = 64;
/// Out-of-order batch numbers held over all of one worker's open runs.
pub const MAX_AHEAD_PER_WORKER: usize = 4096;

/// Per-worker bookkeeping: its runs and its policy lag.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(super) struct WorkerBook {
    /// The key class the worker speaks on (`transitions/<sim|real>/<id>`).
    pub(super) source: Source,
    /// Open runs, with the fold count at which each was last folded into.
    open: HashMap<u64, (RunLedger, u64)>,
    /// Retired runs (gap-free ledgers), oldest first.
    retired: VecDeque<RetiredRun>,
    /// Transitions of the runs forgotten past [`MAX_RETIRED_RUNS`].
    forgotten_transitions: u64,
    /// Batches folded for this worker (the clock of "least recently folded").
    folds: u64,
    pub(super) lag: LagStats,
    pub(super) ack_due: bool,
}

/// A retired run: its id, its gap-free ledger, and whether an ack of it is due (it was just
/// retired, or a batch of it was resent). Acks list the open runs and only these retired
/// ones, so an ack stays small whatever a worker sends.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct RetiredRun {
    run: u64,
    ledger: RunLedger,
    ack_due: bool,
}

/// Whether a batch may be folded into a worker's book.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum BookAdmission {
    /// As its run's ledger decides.
    Ledger(Admission),
    /// A new run while every open run has a gap, or one more out-of-order number past the
    /// worker's bound: not now.
    NoRoom,
}

/// What recording a batch did to the book's bounds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub(super) struct Bookkeeping {
    /// Runs retired to make room.
    pub(super) retired: u64,
    /// Retired runs forgotten past [`MAX_RETIRED_RUNS`].
    pub(super) forgotten: u64,
}

impl WorkerBook {
    /// An empty book of a worker speaking as `source`.
    pub(super) fn new(source: Source) -> WorkerBook {
        WorkerBook {
            source,
            open: HashMap::new(),
            retired: VecDeque::new(),
            forgotten_transitions: 0,
            folds: 0,
            lag: LagStats::default(),
            ack_due: false,
        }
    }

    /// Decides on batch `seq` of run `run`. Does not change state.
    pub(super) fn admit(&self, run: u64, seq: u64, low_water: u64) -> BookAdmission {
        let (ledger, is_open) = match self.open.get(&run) {
            Some((l, _)) => (Some(l), true),
            None => (self.retired_ledger(run), false),
        };
        let admission = ledger.map_or(Admission::New, |l| l.admit(seq, low_water));
        if admission != Admission::New {
            return BookAdmission::Ledger(admission);
        }
        let adds_ahead = ledger.map_or(seq > low_water, |l| l.would_hold_ahead(seq, low_water));
        if adds_ahead && self.ahead_len() >= MAX_AHEAD_PER_WORKER {
            return BookAdmission::NoRoom;
        }
        if !is_open && self.open.len() >= MAX_OPEN_RUNS && self.retirable().is_none() {
            return BookAdmission::NoRoom;
        }
        BookAdmission::Ledger(Admission::New)
    }

    /// Records batch `seq` of run `run` (admitted as new) with `n` transitions, retiring a
    /// run first when the run is not open and the open ones are at the bound.
    pub(super) fn record(&mut self, run: u64, seq: u64, low_water: u64, n: u64) -> Bookkeeping {
        let mut kept = Bookkeeping::default();
        if !self.open.contains_key(&run) {
            if self.open.len() >= MAX_OPEN_RUNS {
                if let Some(old) = self.retirable() {
                    let (ledger, _) = self.open.remove(&old).expect("a retirable run is open");
                    self.retired.push_back(RetiredRun {
                        run: old,
                        ledger,
                        ack_due: true,
                    });
                    kept.retired += 1;
                }
            }
            let ledger = match self.retired.iter().position(|r| r.run == run) {
                Some(i) => self.retired.remove(i).expect("found").ledger,
                None => RunLedger::default(),
            };
            self.open.insert(run, (ledger, 0));
            while self.retired.len() > MAX_RETIRED_RUNS {
                let gone = self.retired.pop_front().expect("over the bound");
                self.forgotten_transitions += gone.ledger.transitions();
                kept.forgotten += 1;
            }
        }
        self.folds += 1;
        let (ledger, last_fold) = self.open.get_mut(&run).expect("opened above");
        ledger.record(seq, low_water, n);
        *last_fold = self.folds;
        kept
    }

    /// Notes a resent batch of run `run`: the worker is acknowledged again, and the run
    /// too if it is retired.
    pub(super) fn resent(&mut self, run: u64) {
        self.ack_due = true;
        if let Some(r) = self.retired.iter_mut().find(|r| r.run == run) {
            r.ack_due = true;
        }
    }

    /// What the learner holds of each open run and of each retired run due an ack (whose
    /// flags this clears).
    pub(super) fn take_run_acks(&mut self) -> Vec<RunAck> {
        self.ack_due = false;
        let open = self.open.iter().map(|(&r, (l, _))| (r, l));
        let retired = self
            .retired
            .iter_mut()
            .filter_map(|r| std::mem::take(&mut r.ack_due).then_some((r.run, &r.ledger)));
        open.chain(retired)
            .filter_map(|(run_id, l)| {
                Some(RunAck {
                    run_id,
                    highest_contiguous_seq: l.highest_contiguous()?,
                    transitions: l.transitions(),
                })
            })
            .collect()
    }

    /// Transitions folded for this worker, over every run it had.
    pub(super) fn transitions(&self) -> u64 {
        self.ledgers()
            .map(RunLedger::transitions)
            .fold(self.forgotten_transitions, u64::saturating_add)
    }

    /// Checks a book read from a checkpoint: within its bounds, every ledger within its
    /// own, the retired ones gap-free. Returns its transitions.
    pub(super) fn check(&self) -> Result<u64, String> {
        if self.open.len() > MAX_OPEN_RUNS || self.retired.len() > MAX_RETIRED_RUNS {
            return Err(format!(
                "a worker holds {} open and {} retired runs, past the bounds {MAX_OPEN_RUNS} and \
                 {MAX_RETIRED_RUNS}",
                self.open.len(),
                self.retired.len()
            ));
        }
        if self.retired.iter().any(|r| r.ledger.has_gap()) {
            return Err("a retired run has a gap".into());
        }
        let mut total = self.forgotten_transitions;
        for ledger in self.ledgers() {
            ledger.check()?;
            total = total
                .checked_add(ledger.transitions())
                .ok_or("a worker's transitions overflow")?;
        }
        Ok(total)
    }

    fn ledgers(&self) -> impl Iterator<Item = &RunLedger> {
        let open = self.open.values().map(|(l, _)| l);
        open.chain(self.retired.iter().map(|r| &r.ledger))
    }

    fn retired_ledger(&self, run: u64) -> Option<&RunLedger> {
        self.retired
            .iter()
            .find(|r| r.run == run)
            .map(|r| &r.ledger)
    }

    /// The least recently folded open run without a gap.
    fn retirable(&self) -> Option<u64> {
        self.open
            .iter()
            .filter(|(_, (l, _))| !l.has_gap())
            .min_by_key(|(_, &(_, last_fold))| last_fold)
            .map(|(&r, _)| r)
    }

    fn ahead_len(&self) -> usize {
        self.open.values().map(|(l, _)| l.ahead_len()).sum()
    }
}

/// Running min / mean / max of `published version - acting version` over batches.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub(super) struct LagStats {
    pub(super) batches: u64,
    pub(super) sum: u64,
    pub(super) min: u64,
    pub(super) max: u64,
}

impl LagStats {
    pub(super) fn add(&mut self, lag: u64) {
        self.min = if self.batches == 0 {
            lag
        } else {
            self.min.min(lag)
        };
        self.max = self.max.max(lag);
        self.sum += lag;
        self.batches += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fold(book: &mut WorkerBook, run: u64, seq: u64) -> BookAdmission {
        let a = book.admit(run, seq, 0);
        match a {
            NEW => {
                book.record(run, seq, 0, 1);
            }
            DUP => book.resent(run),
            _ => {}
        }
        a
    }

    const NEW: BookAdmission = BookAdmission::Ledger(Admission::New);
    const DUP: BookAdmission = BookAdmission::Ledger(Admission::Duplicate);

    #[test]
    fn a_flood_of_runs_stays_bounded_and_a_retired_run_still_dedups_and_resumes() {
        let mut book = WorkerBook::new(Source::Real);
        // The first run: seq 0 and 1 folded, then many newer runs.
        assert_eq!(fold(&mut book, 1, 0), NEW);
        assert_eq!(fold(&mut book, 1, 1), NEW);
        for run in 2..=(MAX_OPEN_RUNS as u64) {
            assert_eq!(fold(&mut book, run, 0), NEW);
        }
        // One more run retires run 1 (the least recently folded); it still dedups...
        assert_eq!(fold(&mut book, 100, 0), NEW);
        assert_eq!(book.open.len(), MAX_OPEN_RUNS);
        assert_eq!(book.retired.len(), 1);
        // Retired, it is acknowledged once more, then no longer: acks stay small...
        let acked = |book: &mut WorkerBook, run| {
            let acks = book.take_run_acks();
            assert!(acks.len() <= MAX_OPEN_RUNS + 1);
            acks.into_iter().find(|a| a.run_id == run)
        };
        assert_eq!(
            acked(&mut book, 1).map(|a| a.highest_contiguous_seq),
            Some(1)
        );
        assert_eq!(acked(&mut book, 1), None);
        // ...until a batch of it is resent: a duplicate, acknowledged again.
        assert_eq!(fold(&mut book, 1, 0), DUP);
        assert_eq!(fold(&mut book, 1, 1), DUP);
        assert_eq!(acked(&mut book, 1).map(|a| a.transitions), Some(2));
        // Its next batch reopens it and folds: nothing lost, nothing twice.
        assert_eq!(fold(&mut book, 1, 2), NEW);
        assert!(book.open.contains_key(&1));
        assert_eq!(
            acked(&mut book, 1).map(|a| a.highest_contiguous_seq),
            Some(2)
        );
        // A flood of a million fresh runs keeps the book bounded and every transition counted.
        for run in 1000..1_001_000 {
            assert_eq!(fold(&mut book, run, 0), NEW);
        }
        assert_eq!(book.open.len(), MAX_OPEN_RUNS);
        assert_eq!(book.retired.len(), MAX_RETIRED_RUNS);
        assert_eq!(
            book.transitions(),
            3 + (MAX_OPEN_RUNS as u64 - 1) + 1 + 1_000_000
        );
        assert_eq!(book.check(), Ok(book.transitions()));
        assert!(book.take_run_acks().len() <= MAX_OPEN_RUNS + MAX_RETIRED_RUNS);
        assert_eq!(book.take_run_acks().len(), MAX_OPEN_RUNS);
    }

    #[test]
    fn runs_with_gaps_are_never_retired_and_a_new_run_waits_for_them() {
        let mut book = WorkerBook::new(Source::Real);
        for run in 0..MAX_OPEN_RUNS as u64 {
            assert_eq!(fold(&mut book, run, 1), NEW, "seq 0 missing: a gap");
        }
        assert_eq!(fold(&mut book, 99, 0), BookAdmission::NoRoom);
        // The gap of run 3 closes (its seq 0 is resent): now run 3 can retire.
        assert_eq!(fold(&mut book, 3, 0), NEW);
        assert_eq!(fold(&mut book, 99, 0), NEW);
        assert_eq!(
            book.retired_ledger(3).map(RunLedger::highest_contiguous),
            Some(Some(1))
        );
        assert_eq!(fold(&mut book, 3, 1), DUP);
    }

    #[test]
    fn out_of_order_numbers_are_bounded_per_worker_and_in_order_ones_always_pass() {
        let mut book = WorkerBook::new(Source::Sim);
        let per_run = MAX_AHEAD_PER_WORKER as u64 / 2;
        for run in [1, 2] {
            for seq in 1..=per_run {
                assert_eq!(fold(&mut book, run, seq), NEW);
            }
        }
        assert_eq!(fold(&mut book, 1, per_run + 5), BookAdmission::NoRoom);
        assert_eq!(fold(&mut book, 3, 7), BookAdmission::NoRoom);
        // seq 0 closes run 1's gap: it adds nothing ahead, and frees what it settles.
        assert_eq!(fold(&mut book, 1, 0), NEW);
        assert_eq!(fold(&mut book, 3, 7), NEW);
    }
}
