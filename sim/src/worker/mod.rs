//! The sim worker process: `M` environments in one process, acting on the learner's latest
//! policy and sending numbered transition batches over Zenoh.
//!
//! - At start it queries `policy/latest` and subscribes to `policy`; a policy is taken when
//!   its fleet, env-spec hash and sizes match and its version is newer than the one held.
//!   The current batch is flushed on each switch, so every batch names the one version that
//!   chose its actions.
//! - **Exploratory rule** before the first policy: uniform random actions, each environment
//!   drawing from its own stream seeded by `(--seed, index)`.
//! - If the learner disappears, the worker keeps acting on the last policy and keeps its
//!   batches in a bounded [`Outbox`] (oldest dropped and counted when full). When a learner's
//!   liveliness token appears it resends everything unacknowledged; it also resends batches
//!   unacknowledged for `--resend-after-ms`.
//! - On SIGINT/SIGTERM it stops acting, waits up to `--drain-ms` for the last
//!   acknowledgements and prints a JSON summary line on stdout.

#![cfg(feature = "worker")]

pub mod env;
pub mod outbox;

pub use env::{EnvArgs, EnvKind};
pub use outbox::Outbox;

use agents::{ActionId, Environment};
use anyhow::Context;
use clap::Args;
use keyexprs::latest;
use keyexprs::presence::LearnerPresence;
use keyexprs::{
    decode, encode, Ack, FleetKeys, PackedTransitions, Policy, Role, Source, TransitionBatch,
    WireMessage, WorkerStats, ZenohArgs, SCHEMA_VERSION,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::borrow::Cow;
use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use zenoh::bytes::ZBytes;
use zenoh::qos::CongestionControl;
use zenoh::{Session, Wait};

/// Options of `sim-worker`.
#[derive(Debug, Clone, Args)]
pub struct WorkerArgs {
    /// Zenoh connection.
    #[command(flatten)]
    pub zenoh: ZenohArgs,
    /// Environment.
    #[command(flatten)]
    pub env: EnvArgs,
    /// Worker id: the last segment of its keys (unique in the fleet).
    #[arg(long, default_value = "w0")]
    pub id: String,
    /// Environments in this process.
    #[arg(long, default_value_t = 4)]
    pub envs: usize,
    /// Seed of the environments' noise and of the exploratory rule.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Steps per second of each environment (0: as fast as it goes).
    #[arg(long, default_value_t = 500.0)]
    pub rate: f64,
    /// Transitions per batch.
    #[arg(long, default_value_t = 256)]
    pub batch: usize,
    /// Send a partial batch once it is this old (ms).
    #[arg(long, default_value_t = 50)]
    pub batch_ms: u64,
    /// Unacknowledged batches kept for resending; beyond this the oldest is dropped.
    #[arg(long, default_value_t = 4096)]
    pub resend_buffer: usize,
    /// Resend a batch unacknowledged for this long (ms).
    #[arg(long, default_value_t = 2000)]
    pub resend_after_ms: u64,
    /// Stats period (ms).
    #[arg(long, default_value_t = 500)]
    pub stats_interval_ms: u64,
    /// On shutdown, wait this long (ms) for the learner to acknowledge what is buffered.
    #[arg(long, default_value_t = 3000)]
    pub drain_ms: u64,
    /// Stop after this many seconds [default: run until SIGINT/SIGTERM].
    #[arg(long)]
    pub duration: Option<f64>,
}

/// What the worker prints on stdout when it stops.
#[derive(Debug, Clone, Serialize)]
pub struct WorkerSummary {
    /// Always `"summary"`.
    pub event: &'static str,
    /// The run id of this process.
    pub run_id: u64,
    /// The final stats.
    #[serde(flatten)]
    pub stats: WorkerStats,
}

/// The newest acceptable policy, written by the Zenoh callbacks, read by the acting loop.
struct PolicySlot {
    latest: Mutex<Option<Arc<Policy>>>,
    version: AtomicU64,
    fleet: String,
    env_hash: u64,
    n_states: usize,
    n_actions: usize,
}

impl PolicySlot {
    /// Takes `payload` if it is a matching, newer policy.
    fn offer(&self, payload: &[u8]) {
        let p: Policy = match decode(payload) {
            Ok(p) => p,
            Err(e) => {
                tracing::warn!("ignoring an undecodable policy: {e}");
                return;
            }
        };
        if p.fleet != self.fleet
            || p.env_hash != self.env_hash
            || !p.is_consistent(self.n_states)
            || p.actions.iter().any(|&a| a as usize >= self.n_actions)
        {
            tracing::warn!(
                "ignoring policy v{} (fleet {:?}, env hash {:#x}): it does not fit this environment",
                p.version,
                p.fleet,
                p.env_hash
            );
            return;
        }
        let mut latest = self.latest.lock().unwrap_or_else(|e| e.into_inner());
        if p.version > self.version.load(Ordering::Acquire) {
            self.version.store(p.version, Ordering::Release);
            *latest = Some(Arc::new(p));
        }
    }
}

/// Runs a sim worker until SIGINT/SIGTERM or `--duration`.
pub async fn run(args: WorkerArgs) -> anyhow::Result<WorkerSummary> {
    let started = Instant::now();
    let keys = FleetKeys::new(&args.zenoh.fleet)?;
    keyexprs::check_segment("worker id", &args.id)?;
    anyhow::ensure!(args.envs > 0, "--envs must be at least 1");
    anyhow::ensure!(args.batch > 0, "--batch must be at least 1");
    let envs = (0..args.envs)
        .map(|i| args.env.instance(stream_seed(args.seed, i as u64, 0)))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let spec = envs[0].spec().clone();
    let sizes = *spec.ram.spec();
    let slot = Arc::new(PolicySlot {
        latest: Mutex::new(None),
        version: AtomicU64::new(0),
        fleet: args.zenoh.fleet.clone(),
        env_hash: keyexprs::env_hash(&spec),
        n_states: sizes.n_states,
        n_actions: sizes.n_actions,
    });

    let session = args.zenoh.open().await.map_err(anyhow::Error::from_boxed)?;
    let _token = session
        .liveliness()
        .declare_token(keys.alive(Role::Sim, &args.id)?)
        .await
        .map_err(anyhow::Error::from_boxed)?;
    let (learners, _learner_watch) = LearnerPresence::watch(&session, &keys)
        .await
        .map_err(anyhow::Error::from_boxed)?;
    let _policy_sub = {
        let slot = slot.clone();
        session
            .declare_subscriber(keys.policy())
            .callback(move |s| slot.offer(&s.payload().to_bytes()))
            .await
            .map_err(anyhow::Error::from_boxed)?
    };
    let (ack_tx, ack_rx) = mpsc::channel::<Ack>();
    let _ack_sub = session
        .declare_subscriber(keys.ack(&args.id)?)
        .callback(move |s| match decode::<Ack>(&s.payload().to_bytes()) {
            Ok(a) => {
                let _ = ack_tx.send(a);
            }
            Err(e) => tracing::warn!("ignoring an undecodable ack: {e}"),
        })
        .await
        .map_err(anyhow::Error::from_boxed)?;
    fetch_latest_policy(&session, &keys, &slot).await;

    let stop = Arc::new(AtomicBool::new(false));
    let actor = Actor {
        run_id: keyexprs::new_run_id(),
        envs,
        rngs: (0..args.envs)
            .map(|i| ChaCha8Rng::seed_from_u64(stream_seed(args.seed, i as u64, 1)))
            .collect(),
        returns: vec![0.0; args.envs],
        discounts: vec![1.0; args.envs],
        gamma: spec.task.gamma,
        recent: VecDeque::new(),
        episodes: 0,
        transitions: 0,
        batches_sent: 0,
        batches_resent: 0,
        policy: None,
        outbox: Outbox::new(args.resend_buffer),
        batch: PackedTransitions::with_capacity(args.batch),
        batch_started: Instant::now(),
        env_hash: slot.env_hash,
        n_actions: sizes.n_actions,
        transitions_key: keys.transitions(Source::Sim, &args.id)?,
        stats_key: keys.stats(Role::Sim, &args.id)?,
        session: session.clone(),
        slot,
        ack_rx,
        learners,
        started,
        args: args.clone(),
    };
    let actor_stop = stop.clone();
    let acting = tokio::task::spawn_blocking(move || actor.run(&actor_stop));
    wait_for_stop(args.duration).await;
    stop.store(true, Ordering::Release);
    let summary = acting.await.context("acting loop panicked")??;
    session.close().await.map_err(anyhow::Error::from_boxed)?;
    Ok(summary)
}

/// Waits for SIGINT, SIGTERM or the duration.
pub async fn wait_for_stop(duration: Option<f64>) {
    let mut term = match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
        Ok(t) => t,
        Err(e) => {
            tracing::error!("cannot listen for SIGTERM: {e}");
            return;
        }
    };
    let timer = async {
        match duration {
            Some(s) => tokio::time::sleep(Duration::from_secs_f64(s.max(0.0))).await,
            None => std::future::pending().await,
        }
    };
    tokio::select! {
        _ = tokio::signal::ctrl_c() => tracing::info!("SIGINT: stopping"),
        _ = term.recv() => tracing::info!("SIGTERM: stopping"),
        _ = timer => tracing::info!("duration elapsed: stopping"),
    }
}

/// Asks `policy/latest` once (bounded by 1 s) so a late joiner starts on the current policy.
async fn fetch_latest_policy(session: &Session, keys: &FleetKeys, slot: &PolicySlot) {
    let offer = |bytes: &[u8]| slot.offer(bytes);
    if let Err(e) = latest::fetch_latest_policy(session, keys, Duration::from_secs(1), offer).await
    {
        tracing::warn!("policy/latest query failed: {e}");
    }
}

/// An independent seed for stream `kind` of environment `index`.
fn stream_seed(seed: u64, index: u64, kind: u64) -> u64 {
    let mut h = agents::ram::Fnv1a::default();
    for v in [seed, index, kind] {
        h.write(&v.to_le_bytes());
    }
    h.finish()
}

/// Episodes whose returns make up `mean_return`.
const RECENT_EPISODES: usize = 100;
/// The acting loop's tick when rate-limited.
const TICK: Duration = Duration::from_millis(10);

/// The acting loop's state (runs on its own thread: physics must not block the runtime).
struct Actor {
    run_id: u64,
    envs: Vec<Box<dyn Environment + Send>>,
    rngs: Vec<ChaCha8Rng>,
    returns: Vec<f64>,
    discounts: Vec<f64>,
    gamma: f64,
    recent: VecDeque<f64>,
    episodes: u64,
    transitions: u64,
    batches_sent: u64,
    batches_resent: u64,
    policy: Option<Arc<Policy>>,
    outbox: Outbox<ZBytes>,
    batch: PackedTransitions<'static>,
    batch_started: Instant,
    env_hash: u64,
    n_actions: usize,
    transitions_key: String,
    stats_key: String,
    session: Session,
    slot: Arc<PolicySlot>,
    ack_rx: mpsc::Receiver<Ack>,
    learners: LearnerPresence,
    started: Instant,
    args: WorkerArgs,
}

impl Actor {
    fn run(mut self, stop: &AtomicBool) -> anyhow::Result<WorkerSummary> {
        let publisher = self
            .session
            .declare_publisher(self.transitions_key.clone())
            .congestion_control(CongestionControl::Block)
            .encoding(TransitionBatch::ENCODING)
            .wait()
            .map_err(anyhow::Error::from_boxed)?;
        let send = |payload: ZBytes| {
            if let Err(e) = publisher.put(payload).wait() {
                tracing::warn!("publishing a batch failed: {e}");
            }
        };
        let resend_after = Duration::from_millis(self.args.resend_after_ms);
        let batch_age = Duration::from_millis(self.args.batch_ms);
        let stats_every = Duration::from_millis(self.args.stats_interval_ms.max(10));
        let mut learner_seen = self.learners.appearances();
        let mut last_stats = Instant::now();
        let mut credit = 0.0;
        let mut last_tick = Instant::now();
        while !stop.load(Ordering::Acquire) {
            self.switch_policy(&send)?;
            let now = Instant::now();
            let steps = if self.args.rate > 0.0 {
                credit += self.args.rate * now.duration_since(last_tick).as_secs_f64();
                let n = credit.floor();
                credit -= n;
                n as usize
            } else {
                self.args.batch.div_ceil(self.envs.len())
            };
            last_tick = now;
            for _ in 0..steps {
                for i in 0..self.envs.len() {
                    self.step_env(i);
                    if self.batch.len() >= self.args.batch {
                        self.flush(&send)?;
                    }
                }
            }
            if !self.batch.is_empty() && self.batch_started.elapsed() >= batch_age {
                self.flush(&send)?;
            }
            self.take_acks();
            if let Some(after) = self.learners.resend_delay(&mut learner_seen, resend_after) {
                for p in self.outbox.due(Instant::now(), after) {
                    self.batches_resent += 1;
                    send(p);
                }
            }
            if last_stats.elapsed() >= stats_every {
                last_stats = Instant::now();
                self.publish_stats();
            }
            if self.args.rate > 0.0 {
                std::thread::sleep(TICK.saturating_sub(now.elapsed()));
            }
        }
        self.flush(&send)?;
        let deadline = Instant::now() + Duration::from_millis(self.args.drain_ms);
        let mut last_resend = Instant::now();
        while !self.outbox.is_empty() && Instant::now() < deadline {
            self.take_acks();
            if last_resend.elapsed() >= Duration::from_millis(500) {
                last_resend = Instant::now();
                for p in self.outbox.due(last_resend, Duration::from_millis(500)) {
                    self.batches_resent += 1;
                    send(p);
                }
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        self.take_acks();
        self.publish_stats();
        Ok(WorkerSummary {
            event: "summary",
            run_id: self.run_id,
            stats: self.stats(),
        })
    }

    /// Steps environment `i` once with the policy's action, or the exploratory rule.
    fn step_env(&mut self, i: usize) {
        let s = self.envs[i].state() as usize;
        let action = match &self.policy {
            Some(p) => p.actions[s],
            None => self.rngs[i].random_range(0..self.n_actions) as ActionId,
        };
        let step = self.envs[i].step(action);
        if self.batch.is_empty() {
            self.batch_started = Instant::now();
        }
        self.batch.push(&step.transition);
        self.transitions += 1;
        self.returns[i] += self.discounts[i] * step.transition.reward as f64;
        self.discounts[i] *= self.gamma;
        if step.done {
            self.discounts[i] = 1.0;
            self.episodes += 1;
            if self.recent.len() == RECENT_EPISODES {
                self.recent.pop_front();
            }
            self.recent.push_back(self.returns[i]);
            self.returns[i] = 0.0;
        }
    }

    /// Switches to a newer policy if one arrived, flushing the batch of the old one first.
    fn switch_policy(&mut self, send: &impl Fn(ZBytes)) -> anyhow::Result<()> {
        let held = self.policy.as_ref().map_or(0, |p| p.version);
        if self.slot.version.load(Ordering::Acquire) == held {
            return Ok(());
        }
        let newer = self
            .slot
            .latest
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .clone();
        if let Some(p) = newer.filter(|p| p.version > held) {
            self.flush(send)?;
            println!(
                "{{\"event\":\"policy\",\"version\":{},\"ms_since_start\":{}}}",
                p.version,
                self.started.elapsed().as_millis()
            );
            self.policy = Some(p);
        }
        Ok(())
    }

    /// Numbers, encodes, sends and holds the current batch.
    fn flush(&mut self, send: &impl Fn(ZBytes)) -> anyhow::Result<()> {
        if self.batch.is_empty() {
            return Ok(());
        }
        let batch = TransitionBatch {
            schema_version: SCHEMA_VERSION,
            fleet: Cow::Borrowed(&self.args.zenoh.fleet),
            env_hash: self.env_hash,
            source: Source::Sim,
            worker_id: Cow::Borrowed(&self.args.id),
            run_id: self.run_id,
            seq: self.outbox.next_seq(),
            low_water: self.outbox.low_water(),
            policy_version: self.policy.as_ref().map_or(0, |p| p.version),
            transitions: self.batch.view(),
        };
        let payload = ZBytes::from(encode(&batch)?);
        let n = self.batch.len() as u64;
        self.batch.clear();
        send(payload.clone());
        self.batches_sent += 1;
        self.outbox.hold(payload, n, Instant::now());
        Ok(())
    }

    fn take_acks(&mut self) {
        while let Ok(ack) = self.ack_rx.try_recv() {
            if let Some(r) = ack.runs.iter().find(|r| r.run_id == self.run_id) {
                self.outbox.ack(r.highest_contiguous_seq);
            }
        }
    }

    fn stats(&self) -> WorkerStats {
        WorkerStats {
            id: self.args.id.clone(),
            env: self.args.env.env.name().to_owned(),
            n_envs: self.envs.len() as u32,
            policy_version: self.policy.as_ref().map_or(0, |p| p.version),
            transitions: self.transitions,
            batches_sent: self.batches_sent,
            batches_resent: self.batches_resent,
            acked_transitions: self.outbox.acked_transitions,
            buffered_batches: self.outbox.len() as u64,
            dropped_batches: self.outbox.dropped_batches,
            dropped_transitions: self.outbox.dropped_transitions,
            episodes: self.episodes,
            mean_return: if self.recent.is_empty() {
                0.0
            } else {
                self.recent.iter().sum::<f64>() / self.recent.len() as f64
            },
            learner_alive: self.learners.any_alive(),
        }
    }

    fn publish_stats(&self) {
        keyexprs::stats::publish_stats(&self.session, &self.stats_key, &self.stats());
    }
}
