//! The bounded queue between Zenoh's subscriber callback and the ingest thread. It holds at
//! most [`INGEST_QUEUE_BYTES`] of payload: a callback that would overfill it waits, which
//! holds Zenoh's receive thread and so pushes back on the senders over TCP, instead of the
//! learner's memory growing with whatever they send.

use std::collections::VecDeque;
use std::sync::{Condvar, Mutex, MutexGuard};
use std::time::Duration;
use zenoh::sample::Sample;

/// The most payload bytes the queue holds: 16 of the largest messages a session accepts
/// ([`MAX_MESSAGE_BYTES`](keyexprs::runtime::MAX_MESSAGE_BYTES)), thousands of ordinary
/// batches.
pub const INGEST_QUEUE_BYTES: usize = 64 << 20;

/// Samples waiting for the ingest thread, bounded by their payload bytes.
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
        let len = sample.payload().len();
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
        q.bytes -= sample.payload().len();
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
        let (q, pusher) = full(100, 60, 60);
        assert!(
            !pusher.is_finished(),
            "the second sample would overfill the queue"
        );
        assert_eq!(q.lock().bytes, 60);
        assert_eq!(q.pop(Duration::ZERO).map(|s| s.payload().len()), Some(60));
        pusher.join().unwrap();
        assert_eq!(q.lock().bytes, 60);
        assert!(q.pop(Duration::ZERO).is_some());
        assert!(q.pop(Duration::from_millis(10)).is_none());
        // A sample larger than the whole budget still fits an empty queue.
        q.push(sample(500));
        assert_eq!(q.lock().bytes, 500);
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
