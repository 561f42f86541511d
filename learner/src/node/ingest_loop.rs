//! The ingest side: the subscriber whose callback only moves payloads into the bounded
//! [`IngestQueue`], and the ingest thread that drains it into the [`Ingestor`] and runs the cadences (new
//! policy, checkpoint + ack, stats).

use super::args::LearnerArgs;
use super::queue::{IngestQueue, INGEST_QUEUE_BYTES};
use super::run::LearnerSummary;
use super::shared::Shared;
use crate::checkpoint::{AgentConfig, Checkpoint, StateStore};
use crate::curve::Curve;
use crate::ingest::{AckOrigin, IngestOutcome, Ingestor};
use crate::policy_maker::PolicyRequest;
use agents::learners::AnyLearner;
use agents::model::SimToReal;
use keyexprs::runtime::LogBudget;
use keyexprs::{encode, Ack, FleetKeys, LearnerStats, Role, WireMessage};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::Sender;
use std::sync::Arc;
use std::time::{Duration, Instant};
use zenoh::pubsub::Subscriber;
use zenoh::sample::Sample;
use zenoh::{Session, Wait};

/// Subscribes to every worker's transitions; the callback only queues each sample (its key
/// names the sender, its payload is the batch) on the bounded [`IngestQueue`], waiting only
/// while that is full.
pub(super) async fn subscribe(
    session: &Session,
    keys: &FleetKeys,
) -> anyhow::Result<(Subscriber<()>, Arc<IngestQueue>)> {
    let queue = Arc::new(IngestQueue::new(INGEST_QUEUE_BYTES));
    let subscriber = {
        let queue = queue.clone();
        session
            .declare_subscriber(keys.all_transitions())
            .callback(move |s| queue.push(s))
            .await
            .map_err(anyhow::Error::from_boxed)?
    };
    Ok((subscriber, queue))
}

/// Rejected batches logged per second at most: a flood of bad batches costs counters, not
/// gigabytes of logs.
pub(super) const REJECT_LOG_LINES_PER_S: u32 = 20;

/// The ingest thread's state.
pub(super) struct IngestLoop {
    pub(super) ingestor: Ingestor,
    pub(super) queue: Arc<IngestQueue>,
    /// Requests to the policy maker; `None` once it is told to stop.
    pub(super) maker_tx: Option<Sender<PolicyRequest>>,
    pub(super) session: Session,
    pub(super) keys: FleetKeys,
    pub(super) shared: Arc<Shared>,
    pub(super) args: LearnerArgs,
    pub(super) started: Instant,
    pub(super) env_hash: u64,
    /// What the checkpoint records of the agent's configuration.
    pub(super) agent_config: AgentConfig,
    /// The snapshots and the ingest log (`None`: `--ephemeral`).
    pub(super) store: Option<StateStore>,
    /// The policy version last written to the ingest log.
    pub(super) logged_version: u64,
    /// Who the acknowledgements are from.
    pub(super) ack_origin: AckOrigin,
    /// The learning-curve writer (`--curve`).
    pub(super) curve: Option<Curve>,
    /// When the checkpoint was last known current (written, or found unchanged).
    pub(super) checkpointed_at: Option<Instant>,
    /// Checkpoint writes that failed.
    pub(super) checkpoint_failures: u64,
    /// Rounds of acks since the state was last made durable (the `ack_before_durable`
    /// fault switch only).
    pub(super) rounds_since_sync: u32,
    /// Rejected batches are logged at most this many a second (each is counted anyway).
    pub(super) reject_log: LogBudget,
}

impl IngestLoop {
    /// Ingests and runs the cadences until `stop`; then drains the queue and closes it.
    pub(super) fn run(mut self, stop: &AtomicBool) -> IngestLoop {
        let publish_every = self.args.publish_every.max(1);
        let publish_interval = Duration::from_millis(self.args.publish_interval_ms);
        let ack_interval = Duration::from_millis(self.args.ack_interval_ms.max(1));
        let stats_interval = Duration::from_millis(self.args.stats_interval_ms.max(1));
        // A resumed learner makes a policy at once (its counts are all fresh), so late
        // joiners get a policy right after a restart.
        let mut requested_at = 0;
        let mut last_request = Instant::now()
            .checked_sub(publish_interval)
            .unwrap_or_else(Instant::now);
        let (mut last_ack, mut last_stats) = (Instant::now(), Instant::now());
        let mut stats_at = self.total();
        loop {
            if let Some(sample) = self.queue.pop(Duration::from_millis(5)) {
                self.ingest(&sample);
            }
            if stop.load(Ordering::Acquire) {
                while let Some(sample) = self.queue.pop(Duration::ZERO) {
                    self.ingest(&sample);
                }
                self.queue.close();
                break;
            }
            let version = self.shared.version.load(Ordering::Acquire);
            self.ingestor.set_published_version(version);
            let total = self.total();
            let fresh = total.saturating_sub(requested_at);
            let due =
                fresh >= publish_every || (fresh > 0 && last_request.elapsed() >= publish_interval);
            if due && self.shared.maker_idle.load(Ordering::Acquire) {
                if let Err(e) = self.request_policy() {
                    tracing::error!("cannot hand counts to the policy maker: {e:#}");
                }
                requested_at = total;
                last_request = Instant::now();
            }
            if last_ack.elapsed() >= ack_interval {
                last_ack = Instant::now();
                if let Err(e) = self.durable_ack(version, None) {
                    tracing::error!("checkpoint failed, acknowledgements held back: {e:#}");
                }
            }
            if last_stats.elapsed() >= stats_interval {
                let rate =
                    total.saturating_sub(stats_at) as f64 / last_stats.elapsed().as_secs_f64();
                last_stats = Instant::now();
                stats_at = total;
                self.publish_stats(rate);
            }
        }
        self
    }

    /// Sim plus real transitions folded.
    pub(super) fn total(&self) -> u64 {
        let s = self.ingestor.state();
        s.sim_transitions + s.real_transitions
    }

    fn ingest(&mut self, sample: &Sample) {
        let key = sample.key_expr().as_str();
        let payload = sample.payload().to_bytes();
        match self.ingestor.ingest(key, &payload) {
            Ok(IngestOutcome::Folded { .. }) => {
                if let Some(store) = &mut self.store {
                    store.log_batch(key, &payload);
                }
            }
            Ok(IngestOutcome::Duplicate) => {}
            Err(e) => {
                if self.reject_log.allow("rejected batches") {
                    tracing::warn!("rejected a batch: {e}");
                }
            }
        }
    }

    fn request_policy(&mut self) -> anyhow::Result<()> {
        let Some(tx) = &self.maker_tx else {
            return Ok(());
        };
        let s = self.ingestor.state();
        let req = PolicyRequest {
            counts: SimToReal {
                prior_strength: self.args.sim_prior_strength,
                real_weight: self.args.real_weight,
            }
            .merge(&s.sim, &s.real)?,
            sim_transitions: s.sim_transitions,
            real_transitions: s.real_transitions,
        };
        self.shared.maker_idle.store(false, Ordering::Release);
        tx.send(req)
            .map_err(|_| anyhow::anyhow!("policy-maker thread gone"))
    }

    /// Checkpoints (when configured and something changed), then sends the acks due.
    /// Makes what was folded durable (unless `--ephemeral`), then acknowledges it. The agent
    /// a snapshot holds is `final_agent` if given (at shutdown), else the latest published.
    pub(super) fn durable_ack(
        &mut self,
        version: u64,
        final_agent: Option<AnyLearner>,
    ) -> anyhow::Result<()> {
        if keyexprs::fault_armed!("ack_before_durable") {
            // Broken on purpose: acks go out first, and the state is made durable only at
            // every tenth round (and at shutdown).
            self.send_acks();
            self.rounds_since_sync += 1;
            if self.rounds_since_sync < 10 && final_agent.is_none() {
                return Ok(());
            }
            self.rounds_since_sync = 0;
        }
        let IngestLoop {
            store,
            ingestor,
            args,
            env_hash,
            agent_config,
            ack_origin,
            shared,
            logged_version,
            ..
        } = self;
        if let Some(store) = store {
            if version != *logged_version {
                store.log_version(version);
                *logged_version = version;
            }
            let snapshot = || Checkpoint {
                fleet: args.zenoh.fleet.clone(),
                env_hash: *env_hash,
                agent_config: Some(agent_config.clone()),
                epoch: ack_origin.epoch,
                log_generation: 0,
                version,
                ingest: ingestor.state().clone(),
                agent: final_agent.or_else(|| {
                    shared
                        .agent
                        .lock()
                        .unwrap_or_else(|e| e.into_inner())
                        .clone()
                }),
            };
            if let Err(e) = store.sync(snapshot) {
                self.checkpoint_failures += 1;
                return Err(e);
            }
            self.checkpointed_at = Some(Instant::now());
        }
        self.send_acks();
        Ok(())
    }

    /// Sends the acknowledgements due since the last round.
    fn send_acks(&mut self) {
        for ack in self.ingestor.take_acks(&self.ack_origin) {
            self.send_ack(&ack);
        }
    }

    fn send_ack(&self, ack: &Ack) {
        let sent = self
            .keys
            .ack(&ack.worker_id)
            .map_err(anyhow::Error::from)
            .and_then(|key| Ok((key, encode(ack)?)))
            .and_then(|(key, bytes)| {
                self.session
                    .put(key, bytes)
                    .encoding(Ack::ENCODING)
                    .wait()
                    .map_err(anyhow::Error::from_boxed)
            });
        if let Err(e) = sent {
            tracing::warn!("acknowledging {} failed: {e:#}", ack.worker_id);
        }
    }

    fn stats(&self, rate: f64) -> LearnerStats {
        let s = self.ingestor.state();
        let last_plan = *self
            .shared
            .last_plan
            .lock()
            .unwrap_or_else(|e| e.into_inner());
        LearnerStats {
            id: self.args.id.clone(),
            agent: self.args.agent.name().to_owned(),
            uptime_s: self.started.elapsed().as_secs_f64(),
            policy_version: self.shared.version.load(Ordering::Acquire),
            sim_transitions: s.sim_transitions,
            real_transitions: s.real_transitions,
            transitions_per_s: rate,
            known_fraction: f64::from_bits(self.shared.known_fraction_bits.load(Ordering::Acquire)),
            n_types: self.shared.n_types.load(Ordering::Acquire) as u32,
            batches: s.batches,
            duplicates: s.duplicates,
            rejected: s.rejected,
            retired_runs: s.retired_runs,
            forgotten_runs: s.forgotten_runs,
            lag: self.ingestor.lag(),
            checkpoint_age_s: self.checkpointed_at.map(|t| t.elapsed().as_secs_f64()),
            checkpoint_failures: self.checkpoint_failures,
            checkpoint_bytes_written: self.store.as_ref().map_or(0, StateStore::bytes_written),
            planner_alive: self.shared.planner_alive.load(Ordering::Acquire),
            last_plan_age_s: last_plan.map(|(at, _)| at.elapsed().as_secs_f64()),
            last_plan_s: last_plan.map(|(_, took)| took.as_secs_f64()),
            stats_interval_s: Some(self.args.stats_interval_ms as f64 / 1000.0),
        }
    }

    /// Publishes the stats (and records them on the learning curve).
    pub(super) fn publish_stats(&self, rate: f64) {
        let stats = self.stats(rate);
        if let Some(Err(e)) = self.curve.as_ref().map(|c| c.record(&stats)) {
            tracing::warn!("writing the learning curve failed: {e:#}");
        }
        match self.keys.stats(Role::Learner, &self.args.id) {
            Ok(key) => keyexprs::runtime::publish_stats(&self.session, &key, &stats),
            Err(e) => tracing::warn!("publishing stats failed: {e}"),
        }
    }

    /// What the learner prints when it stops, at policy `version`.
    pub(super) fn summary(&self, version: u64) -> LearnerSummary {
        let s = self.ingestor.state();
        LearnerSummary {
            event: "summary",
            policy_version: version,
            sim_transitions: s.sim_transitions,
            real_transitions: s.real_transitions,
            sim_count_total: s.sim.total(),
            batches: s.batches,
            duplicates: s.duplicates,
            rejected: s.rejected,
            per_worker: self.ingestor.worker_transitions().into_iter().collect(),
            lag: self.ingestor.lag(),
        }
    }
}
