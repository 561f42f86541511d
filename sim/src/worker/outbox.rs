//! The worker's bounded in-memory resend store: every batch sent stays here until the learner
//! acknowledges it. When the buffer is full the oldest batch is dropped and counted; the
//! batches' `low_water` then tells the learner not to wait for it (sim data is cheap: a
//! worker never blocks on a missing learner).

use keyexprs::runtime::{HeldBatch, ResendStore};
use keyexprs::Ack;
use std::collections::VecDeque;
use std::convert::Infallible;
use std::time::{Duration, Instant};

/// One unacknowledged batch.
#[derive(Debug, Clone)]
struct Pending {
    seq: u64,
    payload: Vec<u8>,
    transitions: u64,
    sent_at: Instant,
}

/// The unacknowledged batches of one run.
#[derive(Debug, Clone)]
pub struct Outbox {
    capacity: usize,
    pending: VecDeque<Pending>,
    /// Batches acknowledged.
    pub acked_batches: u64,
    /// Transitions in acknowledged batches.
    pub acked_transitions: u64,
    /// Batches dropped from the full buffer.
    pub dropped_batches: u64,
    /// Transitions in dropped batches.
    pub dropped_transitions: u64,
}

impl Outbox {
    /// A buffer holding at most `capacity` (at least 1) unacknowledged batches.
    pub fn new(capacity: usize) -> Self {
        Outbox {
            capacity: capacity.max(1),
            pending: VecDeque::new(),
            acked_batches: 0,
            acked_transitions: 0,
            dropped_batches: 0,
            dropped_transitions: 0,
        }
    }

    /// Holds batch `seq`, dropping the oldest if full.
    pub fn hold(&mut self, seq: u64, payload: Vec<u8>, transitions: u64, now: Instant) {
        if self.pending.len() == self.capacity {
            if let Some(old) = self.pending.pop_front() {
                self.dropped_batches += 1;
                self.dropped_transitions += old.transitions;
            }
        }
        self.pending.push_back(Pending {
            seq,
            payload,
            transitions,
            sent_at: now,
        });
    }

    /// Frees every batch with `seq <= highest_contiguous`.
    pub fn ack(&mut self, highest_contiguous: u64) {
        while let Some(p) = self.pending.front() {
            if p.seq > highest_contiguous {
                break;
            }
            self.acked_batches += 1;
            self.acked_transitions += p.transitions;
            self.pending.pop_front();
        }
    }

    /// Batches held.
    pub fn len(&self) -> usize {
        self.pending.len()
    }

    /// Whether every batch sent is acknowledged (or dropped).
    pub fn is_empty(&self) -> bool {
        self.pending.is_empty()
    }

    /// The payloads to send again: those last sent before `now - after` (all of them for
    /// `after = 0`). Marks them sent at `now`.
    pub fn due(&mut self, now: Instant, after: Duration) -> Vec<Vec<u8>> {
        self.pending
            .iter_mut()
            .filter(|p| now.saturating_duration_since(p.sent_at) >= after)
            .map(|p| {
                p.sent_at = now;
                p.payload.clone()
            })
            .collect()
    }
}

impl ResendStore for Outbox {
    type Error = Infallible;

    fn hold(&mut self, b: HeldBatch<'_>, now: Instant) -> Result<bool, Infallible> {
        Outbox::hold(self, b.seq, b.payload.to_vec(), b.transitions, now);
        Ok(true)
    }

    fn ack(&mut self, ack: &Ack, run_id: u64) -> Result<(), Infallible> {
        if let Some(r) = ack.runs.iter().find(|r| r.run_id == run_id) {
            Outbox::ack(self, r.highest_contiguous_seq);
        }
        Ok(())
    }

    fn due(&mut self, now: Instant, after: Duration) -> Vec<Vec<u8>> {
        Outbox::due(self, now, after)
    }

    fn lowest_held(&self, _run_id: u64) -> Option<u64> {
        self.pending.front().map(|p| p.seq)
    }

    fn held_batches(&self) -> u64 {
        self.pending.len() as u64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn acks_free_and_overflow_drops_the_oldest() {
        let t0 = Instant::now();
        let mut o = Outbox::new(3);
        for i in 0..5u64 {
            o.hold(i, vec![i as u8], 10 + i, t0);
        }
        assert_eq!((o.dropped_batches, o.dropped_transitions), (2, 21));
        assert_eq!(o.lowest_held(0), Some(2));
        o.ack(3);
        assert_eq!((o.acked_batches, o.acked_transitions), (2, 25));
        assert_eq!(o.len(), 1);
        assert_eq!(o.lowest_held(0), Some(4));
        o.ack(4);
        assert!(o.is_empty());
        assert_eq!(o.lowest_held(0), None);
    }

    #[test]
    fn only_stale_batches_are_due() {
        let t0 = Instant::now();
        let mut o = Outbox::new(8);
        o.hold(0, b"a".to_vec(), 1, t0);
        o.hold(1, b"b".to_vec(), 1, t0 + Duration::from_secs(2));
        let later = t0 + Duration::from_millis(2500);
        assert_eq!(o.due(later, Duration::from_secs(1)), [b"a".to_vec()]);
        assert!(o.due(later, Duration::from_secs(1)).is_empty());
        assert_eq!(o.due(later, Duration::ZERO), [b"a".to_vec(), b"b".to_vec()]);
    }
}
