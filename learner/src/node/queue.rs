//! The bounded queue between Zenoh's subscriber callback and the ingest thread. It holds at
//! most [`INGEST_QUEUE_BYTES`], each sample charged its payload or [`MIN_SAMPLE_CHARGE`],
//! whichever is more: a callback that would overfill it waits, which holds Zenoh's receive
//! thread and so pushes back on the senders over TCP, instead of the learner's memory
//! growing with whatever they send.

use std::collections::VecDeque;
use std::sync::{Condvar, Mutex, MutexGuard};
use std::time::Duration;
use zenoh::sample::Sample;

/// The most payload bytes the queue holds: 16 of the largest messages a session accepts
/// ([`MAX_MESSAGE_BYTES`](keyexprs::runtime::MAX_MESSAGE_BYTES)), thousands of ordinary
/// batches.
pub const INGEST_QUEUE_BYTES: usize = 64 << 20;

/// What a sample costs the queue at least, bytes: a sample's own allocations (its key, its
/// headers) outweigh a tiny payload, so a flood of tiny messages is bounded in count too
/// (at most 16 Ki samples).
pub const MIN_SAMPLE_CHARGE: usize = 4 << 10;

/// What `sample` costs the queue.
fn charge(sample: &Sample) -> usize {
    sample.payload().len().max(MIN_SAMPLE_CHARGE)
}

/// Samples waiting for the ingest thread, bounded by their charged bytes.
pub(super) struct IngestQueue {
    state: Mutex<Queued>,
    changed: Condvar,
    budget: usize,
}

struct Queued {
    samples: VecDeque<Sample>,
    bytes: usize,
    closed: bool,
}

impl IngestQueue {
    /// An empty queue of at most `budget` payload bytes (one sample always fits).
    pub(super) fn new(budget: usize) -> Self {
        IngestQueue {
            state: Mutex::new(Queued {
                samples: VecDeque::new(),
                bytes: 0,
                closed: false,
            }),
            changed: Condvar::new(),
            budget,
        }
    }

    fn lock(&self) -> MutexGuard<'_, Queued> {
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Queues `sample`, waiting while it would not fit. Once the queue is closed it drops the
    /// sample (never acknowledged, so its sender resends it to the next learner).
    pub(super) fn push(&self, sample: Sample) {
        let len = charge(&sample);
        let mut q = self.lock();
        while !q.closed && q.bytes > 0 && q.bytes + len > self.budget {
            q = self.changed.wait(q).unwrap_or_else(|e| e.into_inner());
        }
        if q.closed {
            return;
        }
        q.bytes += len;
        q.samples.push_back(sample);
        self.changed.notify_all();
    }

    /// The oldest sample, waiting at most `limit` for one.
    pub(super) fn pop(&self, limit: Duration) -> Option<Sample> {
        let mut q = self.lock();
        if q.samples.is_empty() {
            q = self
                .changed
                .wait_timeout_while(q, limit, |q| q.samples.is_empty())
                .unwrap_or_else(|e| e.into_inner())
                .0;
        }
        let sample = q.samples.pop_front()?;
        q.bytes -= charge(&sample);
        self.changed.notify_all();
        Some(sample)
    }

    /// Refuses every later sample and releases every waiting callback.
    pub(super) fn close(&self) {
        self.lock().closed = true;
        self.changed.notify_all();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;
    use std::thread::JoinHandle;
    use zenoh::sample::SampleBuilder;

    fn sample(len: usize) -> Sample {
        SampleBuilder::put(zenoh::key_expr::KeyExpr::new("t").unwrap(), vec![0u8; len]).into()
    }

    /// A queue of `budget` bytes holding `first`, and a thread pushing `second` into it.
    fn full(budget: usize, first: usize, second: usize) -> (Arc<IngestQueue>, JoinHandle<()>) {
        let q = Arc::new(IngestQueue::new(budget));
        q.push(sample(first));
        let pusher = {
            let q = q.clone();
            std::thread::spawn(move || q.push(sample(second)))
        };
        std::thread::sleep(Duration::from_millis(100));
        (q, pusher)
    }

    #[test]
    fn a_full_queue_holds_the_sender_until_the_ingest_thread_takes_one() {
        let k = MIN_SAMPLE_CHARGE;
        let (q, pusher) = full(10 * k, 6 * k, 6 * k);
        assert!(
            !pusher.is_finished(),
            "the second sample would overfill the queue"
        );
        assert_eq!(q.lock().bytes, 6 * k);
        assert_eq!(
            q.pop(Duration::ZERO).map(|s| s.payload().len()),
            Some(6 * k)
        );
        pusher.join().unwrap();
        assert_eq!(q.lock().bytes, 6 * k);
        assert!(q.pop(Duration::ZERO).is_some());
        assert!(q.pop(Duration::from_millis(10)).is_none());
        // A sample larger than the whole budget still fits an empty queue.
        q.push(sample(50 * k));
        assert_eq!(q.lock().bytes, 50 * k);
    }

    #[test]
    fn tiny_samples_are_charged_the_minimum_so_their_count_is_bounded() {
        let k = MIN_SAMPLE_CHARGE;
        let (q, pusher) = full(2 * k, 1, 1);
        pusher.join().unwrap();
        assert_eq!(q.lock().bytes, 2 * k);
        let third = {
            let q = q.clone();
            std::thread::spawn(move || q.push(sample(1)))
        };
        std::thread::sleep(Duration::from_millis(100));
        assert!(
            !third.is_finished(),
            "a third one-byte sample overfills a queue of two charges"
        );
        q.pop(Duration::ZERO);
        third.join().unwrap();
        assert_eq!(q.lock().samples.len(), 2);
    }

    #[test]
    fn closing_releases_a_waiting_sender_and_drops_its_sample() {
        let (q, pusher) = full(10, 10, 10);
        assert!(!pusher.is_finished());
        q.close();
        pusher.join().unwrap();
        assert_eq!(q.lock().samples.len(), 1);
    }
}
