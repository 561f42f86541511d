//! The exactly-once sender of transition batches, shared by the sim worker and the robot
//! bridge: one implementation of batching, numbering, holding, acks and resends.
//!
//! Transitions are packed into a batch until it is full, it is older than the batch age, or
//! the policy version changes (so every batch names the one version that chose its actions).
//! A closed batch is numbered `seq = 0, 1, ...` within the run, stamped ([`BatchStamp`]),
//! encoded and handed to the [`ResendStore`] *before* it is published: the store holds it
//! until the learner acknowledges it. A store that cannot take it yet (a full journal) makes
//! the sender defer it, in order, and offer it again on every poll; nothing is dropped here.
//! Each batch carries `low_water`, the lowest sequence number the sender still holds (stored
//! or deferred), so the learner need not wait for numbers below it. Held batches are sent
//! again when a learner (re)appears or once unacknowledged for the resend delay
//! ([`LearnerPresence::resend_delay`]), and every 500 ms while draining at shutdown.

use super::presence::LearnerPresence;
use crate::{
    encode, Ack, BatchStamp, CodecError, FleetKeys, PackedTransitions, TransitionBatch, WireMessage,
};
use agents::model::Transition;
use std::collections::VecDeque;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{mpsc, Arc};
use std::time::{Duration, Instant};
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::qos::CongestionControl;
use zenoh::{Session, Wait};

/// How often held batches go out again while draining at shutdown.
const DRAIN_RESEND: Duration = Duration::from_millis(500);

/// Where a sender keeps the batches it sent until the learner acknowledges them: the sim
/// worker's bounded in-memory outbox, or the robot bridge's on-disk journal.
pub trait ResendStore {
    /// What can go wrong in the store (the journal's disk errors).
    type Error: std::error::Error + Send + Sync + 'static;

    /// Takes `batch`, sent at `now`. `Ok(false)`: the store is full and took nothing.
    fn hold(&mut self, batch: HeldBatch<'_>, now: Instant) -> Result<bool, Self::Error>;

    /// Frees every batch that `ack` covers. `run_id` is the sender's current run; a store
    /// that keeps batches of earlier runs (the journal) frees those that `ack` covers too.
    fn ack(&mut self, ack: &Ack, run_id: u64) -> Result<(), Self::Error>;

    /// The payloads last sent at least `after` ago (every one for `after = 0`), marked as
    /// sent at `now`.
    fn due(&mut self, now: Instant, after: Duration) -> Vec<Vec<u8>>;

    /// The lowest sequence number of run `run_id` still held.
    fn lowest_held(&self, run_id: u64) -> Option<u64>;

    /// Batches held, of every run.
    fn held_batches(&self) -> u64;
}

/// One closed batch as a store takes it.
#[derive(Debug, Clone, Copy)]
pub struct HeldBatch<'a> {
    /// The sender's run.
    pub run_id: u64,
    /// Its sequence number in the run.
    pub seq: u64,
    /// Transitions in it.
    pub transitions: u64,
    /// The encoded [`TransitionBatch`], exactly as published.
    pub payload: &'a [u8],
}

/// The batching and resend settings of a sender.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SenderConfig {
    /// Transitions per batch (at least 1).
    pub batch: usize,
    /// A partial batch is sent once this old.
    pub batch_age: Duration,
    /// A held batch unacknowledged this long is sent again.
    pub resend_after: Duration,
}

/// What a sender has done.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SenderCounters {
    /// Batches closed and numbered.
    pub batches_sent: u64,
    /// Batches published again.
    pub batches_resent: u64,
    /// Ack payloads that did not decode.
    pub bad_acks: u64,
}

/// Why a batch could not be closed.
#[derive(Debug, thiserror::Error)]
pub enum SendError<E: std::error::Error + 'static> {
    /// The batch did not encode.
    #[error("encoding a batch: {0}")]
    Encode(#[from] CodecError),
    /// The store failed.
    #[error("resend store: {0}")]
    Store(#[source] E),
    /// The run used every sequence number below `u64::MAX` (which the learner refuses):
    /// start a new run.
    #[error("the run's sequence numbers are exhausted")]
    SeqExhausted,
}

/// A batch the store could not take yet: `(seq, transitions, payload)`.
type Deferred = (u64, u64, Vec<u8>);

/// The exactly-once sender of one run (see the module docs).
pub struct BatchSender<S: ResendStore> {
    stamp: BatchStamp,
    store: S,
    cfg: SenderConfig,
    publisher: Publisher<'static>,
    acks: mpsc::Receiver<Ack>,
    bad_acks: Arc<AtomicU64>,
    _ack_subscriber: Subscriber<()>,
    learners: LearnerPresence,
    learner_seen: u64,
    next_seq: u64,
    batch: PackedTransitions<'static>,
    batch_policy: u64,
    batch_started: Instant,
    deferred: VecDeque<Deferred>,
    last_drain_resend: Option<Instant>,
    counters: SenderCounters,
}

impl<S: ResendStore> BatchSender<S> {
    /// Declares the publisher on the stamp's `transitions/<source>/<worker>` key and the
    /// subscriber of its `ack/<worker>` key. Blocks; call it on the sending thread.
    pub fn open(
        session: &Session,
        keys: &FleetKeys,
        stamp: BatchStamp,
        store: S,
        learners: LearnerPresence,
        cfg: SenderConfig,
    ) -> zenoh::Result<Self> {
        let publisher = session
            .declare_publisher(keys.transitions(stamp.source, &stamp.worker_id)?)
            .congestion_control(CongestionControl::Block)
            .encoding(TransitionBatch::ENCODING)
            .wait()?;
        let (tx, acks) = mpsc::channel();
        let bad_acks = Arc::new(AtomicU64::new(0));
        let bad = bad_acks.clone();
        let ack_subscriber = session
            .declare_subscriber(keys.ack(&stamp.worker_id)?)
            .callback(
                move |s| match crate::decode::<Ack>(&s.payload().to_bytes()) {
                    Ok(a) => {
                        let _ = tx.send(a);
                    }
                    Err(e) => {
                        bad.fetch_add(1, Ordering::AcqRel);
                        tracing::warn!("ignoring an undecodable ack: {e}");
                    }
                },
            )
            .wait()?;
        let learner_seen = learners.appearances();
        Ok(BatchSender {
            stamp,
            store,
            cfg: SenderConfig {
                batch: cfg.batch.max(1),
                ..cfg
            },
            publisher,
            acks,
            bad_acks,
            _ack_subscriber: ack_subscriber,
            learners,
            learner_seen,
            next_seq: 0,
            batch: PackedTransitions::with_capacity(cfg.batch.max(1)),
            batch_policy: 0,
            batch_started: Instant::now(),
            deferred: VecDeque::new(),
            last_drain_resend: None,
            counters: SenderCounters::default(),
        })
    }

    /// Adds one transition chosen by policy `policy_version`; closes the batch first if it
    /// holds another version's transitions, and after if it is full.
    pub fn push(&mut self, t: &Transition, policy_version: u64) -> Result<(), SendError<S::Error>> {
        if !self.batch.is_empty() && policy_version != self.batch_policy {
            self.flush()?;
        }
        if self.batch.is_empty() {
            self.batch_started = Instant::now();
            self.batch_policy = policy_version;
        }
        self.batch.push(t);
        if self.batch.len() >= self.cfg.batch {
            self.flush()?;
        }
        Ok(())
    }

    /// Closes the current batch: numbers, stamps and encodes it, hands it to the store (or
    /// defers it while the store is full), then publishes it.
    pub fn flush(&mut self) -> Result<(), SendError<S::Error>> {
        if self.batch.is_empty() {
            return Ok(());
        }
        let seq = self.next_seq;
        let next = seq
            .checked_add(1)
            .filter(|&n| n < u64::MAX)
            .ok_or(SendError::SeqExhausted)?;
        let low_water = self.low_water();
        let payload = encode(&self.stamp.batch(
            seq,
            low_water,
            self.batch_policy,
            self.batch.view(),
        ))?;
        let n = self.batch.len() as u64;
        self.batch.clear();
        self.next_seq = next;
        self.counters.batches_sent += 1;
        self.deferred.push_back((seq, n, payload));
        self.store_deferred()
    }

    /// The regular work between pushes: closes a partial batch past its age, applies acks,
    /// stores deferred batches that now fit, and resends what is due.
    pub fn poll(&mut self) -> Result<(), SendError<S::Error>> {
        if !self.batch.is_empty() && self.batch_started.elapsed() >= self.cfg.batch_age {
            self.flush()?;
        }
        self.take_acks()?;
        self.store_deferred()?;
        if let Some(after) = self
            .learners
            .resend_delay(&mut self.learner_seen, self.cfg.resend_after)
        {
            self.resend(after);
        }
        Ok(())
    }

    /// [`Self::poll`] at shutdown: closes the batch and resends what is held every 500 ms,
    /// whether or not a learner is visible. Call it until [`Self::is_settled`] or a deadline.
    pub fn poll_draining(&mut self) -> Result<(), SendError<S::Error>> {
        self.flush()?;
        self.take_acks()?;
        self.store_deferred()?;
        let now = Instant::now();
        if self
            .last_drain_resend
            .is_none_or(|t| now.duration_since(t) >= DRAIN_RESEND)
        {
            self.last_drain_resend = Some(now);
            self.resend(DRAIN_RESEND);
        }
        Ok(())
    }

    /// Publishes every held batch at once (batches recovered from an earlier run).
    pub fn resend_all(&mut self) {
        self.resend(Duration::ZERO);
    }

    /// Whether everything sent is acknowledged: no open batch, nothing deferred or held.
    pub fn is_settled(&self) -> bool {
        self.batch.is_empty() && self.deferred.is_empty() && self.store.held_batches() == 0
    }

    /// The store.
    pub fn store(&self) -> &S {
        &self.store
    }

    /// Batches the store could not take yet, and their transitions.
    pub fn deferred(&self) -> (u64, u64) {
        (
            self.deferred.len() as u64,
            self.deferred.iter().map(|d| d.1).sum(),
        )
    }

    /// The counters.
    pub fn counters(&self) -> SenderCounters {
        SenderCounters {
            bad_acks: self.bad_acks.load(Ordering::Acquire),
            ..self.counters
        }
    }

    /// Whether a learner's liveliness token is visible.
    pub fn learner_alive(&self) -> bool {
        self.learners.any_alive()
    }

    /// The lowest sequence number still held, stored or deferred; the next one if none.
    fn low_water(&self) -> u64 {
        let stored = self.store.lowest_held(self.stamp.run_id);
        let deferred = self.deferred.front().map(|d| d.0);
        [stored, deferred]
            .into_iter()
            .flatten()
            .min()
            .unwrap_or(self.next_seq)
    }

    fn store_deferred(&mut self) -> Result<(), SendError<S::Error>> {
        while let Some((seq, n, payload)) = self.deferred.front() {
            let batch = HeldBatch {
                run_id: self.stamp.run_id,
                seq: *seq,
                transitions: *n,
                payload,
            };
            let stored = self
                .store
                .hold(batch, Instant::now())
                .map_err(SendError::Store)?;
            if !stored {
                tracing::warn!(seq = *seq, "resend store full: batch deferred");
                break;
            }
            if let Some((_, _, payload)) = self.deferred.pop_front() {
                self.publish(payload);
            }
        }
        Ok(())
    }

    fn take_acks(&mut self) -> Result<(), SendError<S::Error>> {
        while let Ok(ack) = self.acks.try_recv() {
            if ack.fleet == self.stamp.fleet && ack.worker_id == self.stamp.worker_id {
                self.store
                    .ack(&ack, self.stamp.run_id)
                    .map_err(SendError::Store)?;
            }
        }
        Ok(())
    }

    fn resend(&mut self, after: Duration) {
        for p in self.store.due(Instant::now(), after) {
            self.counters.batches_resent += 1;
            self.publish(p);
        }
    }

    fn publish(&self, payload: Vec<u8>) {
        if let Err(e) = self.publisher.put(payload).wait() {
            tracing::warn!("publishing a batch failed: {e}");
        }
    }
}
