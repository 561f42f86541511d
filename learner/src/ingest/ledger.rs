//! De-duplication and acknowledgement state of one worker run: which sequence numbers have
//! been folded into the counts.
//!
//! Every `seq < next_seq` is settled (folded, or given up by the worker below its
//! `low_water`); `ahead` holds the folded ones above the first gap. A batch is a duplicate
//! exactly when its `seq` is settled or in `ahead`.

use serde::{Deserialize, Serialize};
use std::collections::BTreeSet;

/// How far past the first gap a run may get before batches are refused: bounds `ahead`.
pub const MAX_AHEAD: u64 = 1 << 16;

/// How far one batch's `low_water` may move a known run's settled mark: a sender's
/// `low_water` retires only its own batches (the key names the sender), and a sim worker
/// whose outbox drops batches during a long partition moves it by thousands, not billions.
/// A new run has no mark, so any `low_water` starts it (a robot resending after the learner
/// lost its checkpoint).
pub const MAX_SETTLE_JUMP: u64 = 1 << 32;

/// The state of one `(worker, run id)`.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct RunLedger {
    next_seq: u64,
    ahead: BTreeSet<u64>,
    transitions: u64,
}

/// Whether a batch may be folded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Admission {
    /// New: fold it, then [`RunLedger::record`] it.
    New,
    /// Already folded (or given up): drop it.
    Duplicate,
    /// So far past the first gap that it would grow the ledger without bound, or with a
    /// `low_water` more than [`MAX_SETTLE_JUMP`] past the settled mark.
    TooFarAhead,
}

impl RunLedger {
    /// Decides on batch `seq` of a sender whose `low_water` is as given. Does not change state.
    pub fn admit(&self, seq: u64, low_water: u64) -> Admission {
        let floor = self.next_seq.max(low_water);
        if seq < floor || self.ahead.contains(&seq) {
            Admission::Duplicate
        } else if seq - floor >= MAX_AHEAD
            || low_water - self.next_seq.min(low_water) > MAX_SETTLE_JUMP
        {
            Admission::TooFarAhead
        } else {
            Admission::New
        }
    }

    /// Records batch `seq` (admitted as [`Admission::New`]) with `n` transitions.
    pub fn record(&mut self, seq: u64, low_water: u64, n: u64) {
        self.transitions += n;
        if low_water > self.next_seq {
            self.next_seq = low_water;
            self.ahead = self.ahead.split_off(&low_water);
        }
        if seq == self.next_seq {
            // `seq < u64::MAX` (checked at ingest), and `ahead` holds only admitted numbers.
            self.next_seq = seq.saturating_add(1);
        } else {
            self.ahead.insert(seq);
        }
        // The mark moved (by `seq` or by `low_water`) onto numbers already folded out of
        // order: they are settled now, so every out-of-order number stays past the mark.
        while self.ahead.remove(&self.next_seq) {
            self.next_seq = self.next_seq.saturating_add(1);
        }
    }

    /// Checks a ledger read from a checkpoint: every out-of-order number lies past the
    /// settled mark and within [`MAX_AHEAD`] of it, and the mark is not `u64::MAX`.
    pub fn check(&self) -> Result<(), String> {
        if self.next_seq == u64::MAX {
            return Err("a run's settled mark is u64::MAX".into());
        }
        match (self.ahead.first(), self.ahead.last()) {
            (Some(&lo), Some(&hi)) if lo <= self.next_seq || hi - self.next_seq > MAX_AHEAD => {
                Err(format!(
                    "a run's out-of-order numbers {lo}..={hi} do not lie within {MAX_AHEAD} past its \
                     settled mark {}",
                    self.next_seq
                ))
            }
            _ => Ok(()),
        }
    }

    /// Whether folding batch `seq` (admitted as new) would hold it out of order, in `ahead`,
    /// rather than settle it.
    pub fn would_hold_ahead(&self, seq: u64, low_water: u64) -> bool {
        seq > self.next_seq.max(low_water)
    }

    /// Whether a batch above a missing one has been folded.
    pub fn has_gap(&self) -> bool {
        !self.ahead.is_empty()
    }

    /// Out-of-order batch numbers held.
    pub fn ahead_len(&self) -> usize {
        self.ahead.len()
    }

    /// The highest sequence number below which everything is settled, if any.
    pub fn highest_contiguous(&self) -> Option<u64> {
        self.next_seq.checked_sub(1)
    }

    /// Transitions of this run folded so far.
    pub fn transitions(&self) -> u64 {
        self.transitions
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn in_order_out_of_order_and_duplicates() {
        let mut l = RunLedger::default();
        assert_eq!(l.highest_contiguous(), None);
        for seq in [0, 1, 3, 4] {
            assert_eq!(l.admit(seq, 0), Admission::New);
            l.record(seq, 0, 10);
        }
        assert_eq!(l.highest_contiguous(), Some(1));
        for seq in [0, 1, 3, 4] {
            assert_eq!(l.admit(seq, 0), Admission::Duplicate);
        }
        l.record(2, 0, 10);
        assert_eq!(l.highest_contiguous(), Some(4));
        assert_eq!(l.transitions(), 50);
    }

    #[test]
    fn low_water_closes_gaps_the_sender_gave_up() {
        let mut l = RunLedger::default();
        l.record(0, 0, 1);
        l.record(5, 0, 1);
        l.record(7, 0, 1);
        assert_eq!(l.highest_contiguous(), Some(0));
        assert_eq!(l.admit(3, 4), Admission::Duplicate);
        assert_eq!(l.admit(6, 4), Admission::New);
        l.record(6, 4, 1);
        assert_eq!(l.highest_contiguous(), Some(3));
        l.record(4, 4, 1);
        assert_eq!(l.highest_contiguous(), Some(7));
    }

    #[test]
    fn a_low_water_onto_a_number_folded_out_of_order_settles_it() {
        let mut l = RunLedger::default();
        l.record(5, 0, 1);
        l.record(6, 0, 1);
        // The sender gave up on 0..5, and its next batch is not the mark's.
        l.record(9, 5, 1);
        assert_eq!(l.highest_contiguous(), Some(6));
        assert_eq!(l.check(), Ok(()));
        assert_eq!(l.admit(5, 5), Admission::Duplicate);
        assert_eq!(l.admit(7, 5), Admission::New);
    }

    #[test]
    fn a_far_jump_is_refused() {
        let l = RunLedger::default();
        assert_eq!(l.admit(MAX_AHEAD, 0), Admission::TooFarAhead);
        assert_eq!(l.admit(MAX_AHEAD, 1), Admission::New);
    }

    #[test]
    fn low_water_moves_a_known_run_only_within_the_window() {
        let mut l = RunLedger::default();
        l.record(0, 0, 1);
        let far = 1 + MAX_SETTLE_JUMP;
        assert_eq!(l.admit(far, far), Admission::New);
        assert_eq!(l.admit(far + 1, far + 1), Admission::TooFarAhead);
    }
}
