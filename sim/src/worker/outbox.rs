//! The worker's bounded resend buffer: every batch sent stays here until the learner
//! acknowledges it. When the buffer is full the oldest batch is dropped and counted; the
//! batches' `low_water` then tells the learner not to wait for it.

use std::collections::VecDeque;
use std::time::{Duration, Instant};

/// One unacknowledged batch.
#[derive(Debug, Clone)]
struct Pending<P> {
    seq: u64,
    payload: P,
    transitions: u64,
    sent_at: Instant,
}

/// Sequence numbering and the unacknowledged batches of one run.
#[derive(Debug, Clone)]
pub struct Outbox<P> {
    capacity: usize,
    pending: VecDeque<Pending<P>>,
    next_seq: u64,
    /// Batches acknowledged.
    pub acked_batches: u64,
    /// Transitions in acknowledged batches.
    pub acked_transitions: u64,
    /// Batches dropped from the full buffer.
    pub dropped_batches: u64,
    /// Transitions in dropped batches.
    pub dropped_transitions: u64,
}

impl<P: Clone> Outbox<P> {
    /// A buffer holding at most `capacity` (at least 1) unacknowledged batches.
    pub fn new(capacity: usize) -> Self {
        Outbox {
            capacity: capacity.max(1),
            pending: VecDeque::new(),
            next_seq: 0,
            acked_batches: 0,
            acked_transitions: 0,
            dropped_batches: 0,
            dropped_transitions: 0,
        }
    }

    /// The sequence number the next batch gets.
    pub fn next_seq(&self) -> u64 {
        self.next_seq
    }

    /// Every sequence number below this is acknowledged or dropped.
    pub fn low_water(&self) -> u64 {
        self.pending.front().map_or(self.next_seq, |p| p.seq)
    }

    /// Holds the just-sent batch numbered [`Outbox::next_seq`], dropping the oldest if full.
    pub fn hold(&mut self, payload: P, transitions: u64, now: Instant) {
        if self.pending.len() == self.capacity {
            if let Some(old) = self.pending.pop_front() {
                self.dropped_batches += 1;
                self.dropped_transitions += old.transitions;
            }
        }
        self.pending.push_back(Pending {
            seq: self.next_seq,
            payload,
            transitions,
            sent_at: now,
        });
        self.next_seq += 1;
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
    pub fn due(&mut self, now: Instant, after: Duration) -> Vec<P> {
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn acks_free_and_overflow_drops_the_oldest() {
        let t0 = Instant::now();
        let mut o = Outbox::new(3);
        for i in 0..5u64 {
            assert_eq!(o.next_seq(), i);
            o.hold(i, 10 + i, t0);
        }
        assert_eq!((o.dropped_batches, o.dropped_transitions), (2, 21));
        assert_eq!(o.low_water(), 2);
        o.ack(3);
        assert_eq!((o.acked_batches, o.acked_transitions), (2, 25));
        assert_eq!(o.len(), 1);
        assert_eq!(o.low_water(), 4);
        o.ack(4);
        assert!(o.is_empty());
        assert_eq!(o.low_water(), 5);
    }

    #[test]
    fn only_stale_batches_are_due() {
        let t0 = Instant::now();
        let mut o = Outbox::new(8);
        o.hold("a", 1, t0);
        o.hold("b", 1, t0 + Duration::from_secs(2));
        let later = t0 + Duration::from_millis(2500);
        assert_eq!(o.due(later, Duration::from_secs(1)), ["a"]);
        assert!(o.due(later, Duration::from_secs(1)).is_empty());
        assert_eq!(o.due(later, Duration::ZERO), ["a", "b"]);
    }
}
