//! The learner process: Zenoh wiring, the ingest and planning threads, cadences, signals.
//!
//! Threads: Zenoh's callback only moves each transition payload into an unbounded channel
//! (it never blocks Zenoh's receive thread); the **ingest thread** drains it into the
//! [`Ingestor`] and runs every cadence (plan, checkpoint + ack, stats); the **planning
//! thread** runs the agent's update and publishes each policy. The ingest thread hands the
//! merged counts over only when the planner is idle, so ingestion never waits on EM.
//!
//! Cadences: a new policy after `--publish-every` new transitions or `--publish-interval-ms`,
//! whichever comes first, and only when new transitions arrived. Every `--ack-interval-ms`
//! the learner checkpoints (with `--checkpoint`) and then acknowledges, so an ack only
//! covers transitions that are on disk when checkpointing is on.

use crate::checkpoint::{Checkpoint, CHECKPOINT_FORMAT};
use crate::ingest::{IngestConfig, Ingestor};
use crate::plan::{PlanRequest, Planner};
use crate::sim_to_real::SimToReal;
use agents::planning::ValueIteration;
use agents::learners::{AnyLearner, LearnerKind, LearnerParams};
use anyhow::Context;
use clap::Args;
use keyexprs::{Ack, FleetKeys, LearnerStats, POLICY_JSON_ENCODING, Policy, RejectCounts, Role, WireMessage, WorkerLag, encode, to_json};
use keyexprs::runtime::ZenohArgs;
use serde::Serialize;
use agents::envs::EnvArgs;
use keyexprs::runtime::wait_for_stop;
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, Sender};
use std::sync::{Arc, Mutex, RwLock};
use std::time::{Duration, Instant};
use zenoh::bytes::ZBytes;
use zenoh::pubsub::Publisher;
use zenoh::qos::CongestionControl;
use zenoh::{Session, Wait};

/// Options of the `learner` binary.
#[derive(Debug, Clone, Args)]
pub struct LearnerArgs {
    /// Zenoh connection.
    #[command(flatten)]
    pub zenoh: ZenohArgs,
    /// Environment (must match the workers').
    #[command(flatten)]
    pub env: EnvArgs,
    /// Node id (`stats/learner/<id>`, `alive/learner/<id>`).
    #[arg(long, default_value = "learner")]
    pub id: String,
    /// Agent: sc_rmax, rmax, or oracle (RAM-Rmax given the true types; grid only).
    #[arg(long, default_value = "sc_rmax", value_parser = parse_kind)]
    pub agent: LearnerKind,
    /// Known-ness threshold m (samples per state-action, or per type-action for SC-Rmax).
    #[arg(long, default_value_t = 10.0)]
    pub m: f64,
    /// SC-Rmax's number of types: `auto` learns it (a Chinese-restaurant prior over types,
    /// `sc_rmax_auto`); a number K fixes it. Only read with `--agent sc_rmax`. `auto` is the
    /// default because nobody knows how many terrains a site has: in the K-sweep it reaches
    /// model precision within 1.1x of SC-Rmax told the true K and beats every wrong K on
    /// the policy; a told K that is right reaches the policy up to 1.9x sooner.
    #[arg(long, default_value = "auto")]
    pub clusters: agents::learners::Clusters,
    /// SC-Rmax's initialisation seed.
    #[arg(long, default_value_t = 0)]
    pub agent_seed: u64,
    /// Value-iteration tolerance.
    #[arg(long, default_value_t = 1e-4)]
    pub vi_tolerance: f64,
    /// Weight w of one real transition in the agent's counts (see `learner::sim_to_real`):
    /// n = min(1, c / N_sim) n_sim + w n_real per state-action.
    #[arg(long, default_value_t = 2.0)]
    pub real_weight: f64,
    /// c: once a state-action has real samples, the most pseudo-counts its sim data still
    /// contributes, so that c / w real samples weigh as much as all the sim ones (pairs without
    /// real data keep all their sim counts). `inf` pools sim and real as n_sim + w n_real.
    #[arg(long, default_value_t = 20.0)]
    pub sim_prior_strength: f64,
    /// Publish a new policy after this many new transitions...
    #[arg(long, default_value_t = 2000)]
    pub publish_every: u64,
    /// ...or after this long (ms), whichever comes first (only when something changed).
    #[arg(long, default_value_t = 250)]
    pub publish_interval_ms: u64,
    /// Checkpoint file: resumed from at start, written atomically on the ack cadence and at
    /// shutdown.
    #[arg(long, value_name = "FILE")]
    pub checkpoint: Option<PathBuf>,
    /// Checkpoint (when --checkpoint is given) and acknowledge this often (ms).
    #[arg(long, default_value_t = 500)]
    pub ack_interval_ms: u64,
    /// Stats period (ms).
    #[arg(long, default_value_t = 500)]
    pub stats_interval_ms: u64,
    /// Stop after this many seconds [default: run until SIGINT/SIGTERM].
    #[arg(long)]
    pub duration: Option<f64>,
    /// Write the learning curve here (curve.csv each stats period, curve.svg).
    #[arg(long, value_name = "DIR")]
    pub curve: Option<PathBuf>,
}

fn parse_kind(s: &str) -> Result<LearnerKind, String> {
    s.parse()
}

/// What the learner prints on stdout when it stops.
#[derive(Debug, Clone, Serialize)]
pub struct LearnerSummary {
    /// Always `"summary"`.
    pub event: &'static str,
    /// The last published version.
    pub policy_version: u64,
    /// Sim transitions in the counts.
    pub sim_transitions: u64,
    /// Real transitions in the counts.
    pub real_transitions: u64,
    /// Sum of the sim count table (equals `sim_transitions`).
    pub sim_count_total: f64,
    /// Batches folded.
    pub batches: u64,
    /// Duplicates dropped.
    pub duplicates: u64,
    /// Rejections by kind.
    pub rejected: RejectCounts,
    /// Transitions folded per worker.
    pub per_worker: BTreeMap<String, u64>,
    /// Policy lag per worker.
    pub lag: Vec<WorkerLag>,
}

/// The latest policy, encoded both ways for `policy/latest`.
#[derive(Clone)]
struct LatestPolicy {
    postcard: ZBytes,
    json: ZBytes,
}

/// State shared by the threads.
struct Shared {
    latest: RwLock<Option<LatestPolicy>>,
    version: AtomicU64,
    known_fraction_bits: AtomicU64,
    n_types: AtomicU64,
    planner_idle: AtomicBool,
    agent: Mutex<Option<AnyLearner>>,
}

/// Runs the learner until SIGINT/SIGTERM or `--duration`.
pub async fn run(mut args: LearnerArgs) -> anyhow::Result<LearnerSummary> {
    let started = Instant::now();
    let keys = FleetKeys::new(&args.zenoh.fleet)?;
    keyexprs::check_segment("node id", &args.id)?;
    agents::model::check_weight(args.real_weight).context("--real-weight")?;
    if args.sim_prior_strength.is_nan() || args.sim_prior_strength <= 0.0 {
        anyhow::bail!("--sim-prior-strength must be positive (inf for plain pooling)");
    }
    let spec = args.env.spec()?;
    let env_hash = spec.fingerprint();
    let cfg = IngestConfig {
        fleet: args.zenoh.fleet.clone(),
        env_hash,
        spec: *spec.ram.spec(),
    };
    let params = LearnerParams {
        m: args.m,
        // SC-Rmax's K comes from --clusters just below; the other agents have no K.
        n_types: 1,
        seed: args.agent_seed,
        vi: ValueIteration {
            tolerance: args.vi_tolerance,
            ..ValueIteration::default()
        },
    };
    let params = match args.agent {
        LearnerKind::ScRmax => {
            let (kind, params) = args.clusters.sc_rmax(params);
            args.agent = kind;
            params
        }
        _ => params,
    };
    let resumed = match &args.checkpoint {
        Some(p) => Checkpoint::load(p)?,
        None => None,
    };
    let (ingestor, last_version, agent) = match resumed {
        Some(c) => {
            anyhow::ensure!(
                c.fleet == cfg.fleet && c.env_hash == env_hash,
                "checkpoint is of fleet {:?} env hash {:#x}, this learner runs fleet {:?} env hash {env_hash:#x}",
                c.fleet,
                c.env_hash,
                cfg.fleet
            );
            let agent = match c.agent {
                Some(a) if agents::learners::Learner::name(&a) == args.agent.name() => a,
                _ => new_agent(&args, &spec, &params)?,
            };
            tracing::info!(
                version = c.version,
                sim = c.ingest.sim_transitions,
                real = c.ingest.real_transitions,
                "resumed from checkpoint"
            );
            (Ingestor::resume(cfg, c.ingest)?, c.version, agent)
        }
        None => (Ingestor::new(cfg), 0, new_agent(&args, &spec, &params)?),
    };

    let session = args.zenoh.open().await.map_err(anyhow::Error::from_boxed)?;
    let shared = Arc::new(Shared {
        latest: RwLock::new(None),
        version: AtomicU64::new(last_version),
        known_fraction_bits: AtomicU64::new(0),
        n_types: AtomicU64::new(0),
        planner_idle: AtomicBool::new(true),
        agent: Mutex::new(None),
    });
    let publisher = session
        .declare_publisher(keys.policy())
        .congestion_control(CongestionControl::Block)
        .encoding(Policy::ENCODING)
        .await
        .map_err(anyhow::Error::from_boxed)?;
    let queryable = session
        .declare_queryable(keys.policy_latest())
        .await
        .map_err(anyhow::Error::from_boxed)?;
    let answering = tokio::spawn(answer_latest(
        queryable,
        keys.policy_latest(),
        shared.clone(),
    ));
    let (batch_tx, batch_rx) = mpsc::channel::<ZBytes>();
    let subscriber = session
        .declare_subscriber(keys.all_transitions())
        .callback(move |s| {
            let _ = batch_tx.send(s.payload().clone());
        })
        .await
        .map_err(anyhow::Error::from_boxed)?;

    // Declared last: a visible token means the subscriber and the queryable are up.
    let _token = session
        .liveliness()
        .declare_token(keys.alive(Role::Learner, &args.id)?)
        .await
        .map_err(anyhow::Error::from_boxed)?;
    let (plan_tx, plan_rx) = mpsc::channel::<PlanRequest>();
    let planner = Planner::new(agent, last_version, args.zenoh.fleet.clone(), env_hash);
    let keep_agent = args.checkpoint.is_some();
    let planning = {
        let shared = shared.clone();
        std::thread::Builder::new()
            .name("planner".into())
            .spawn(move || plan_loop(planner, plan_rx, publisher, &shared, keep_agent))?
    };
    let curve = match &args.curve {
        Some(dir) => Some(crate::curve::Curve::start(&session, &keys, dir)?),
        None => None,
    };
    let stop = Arc::new(AtomicBool::new(false));
    let ingest = IngestLoop {
        ingestor,
        rx: batch_rx,
        plan_tx: Some(plan_tx),
        session: session.clone(),
        keys: keys.clone(),
        shared: shared.clone(),
        args: args.clone(),
        started,
        env_hash,
        saved: (u64::MAX, u64::MAX),
        curve,
    };
    let ingesting = {
        let stop = stop.clone();
        tokio::task::spawn_blocking(move || ingest.run(&stop))
    };
    tracing::info!(agent = args.agent.name(), env_hash = %format!("{env_hash:#x}"), "learner up");
    wait_for_stop(args.duration).await;
    stop.store(true, Ordering::Release);
    let mut ingest = ingesting.await.context("ingest thread panicked")?;
    subscriber
        .undeclare()
        .await
        .map_err(anyhow::Error::from_boxed)?;
    ingest.plan_tx = None;
    let planner = planning
        .join()
        .map_err(|_| anyhow::anyhow!("planner thread panicked"))?;
    ingest.durable_ack(planner.version(), Some(planner.agent().clone()))?;
    ingest.publish_stats(ingest.total() as f64 / started.elapsed().as_secs_f64());
    if let Some(c) = &ingest.curve {
        c.plot()?;
    }
    answering.abort();
    let summary = ingest.summary(planner.version());
    session.close().await.map_err(anyhow::Error::from_boxed)?;
    Ok(summary)
}

fn new_agent(
    args: &LearnerArgs,
    spec: &agents::model::EnvSpec,
    params: &LearnerParams,
) -> anyhow::Result<AnyLearner> {
    let types = args.env.true_types()?;
    AnyLearner::new(args.agent, spec, params, types.as_deref())
        .with_context(|| format!("building agent {}", args.agent.name()))
}

/// Answers `policy/latest`: postcard, or JSON for `?format=json`.
async fn answer_latest(
    queryable: zenoh::query::Queryable<zenoh::handlers::FifoChannelHandler<zenoh::query::Query>>,
    key: String,
    shared: Arc<Shared>,
) {
    while let Ok(q) = queryable.recv_async().await {
        let latest = shared
            .latest
            .read()
            .unwrap_or_else(|e| e.into_inner())
            .clone();
        let res = match latest {
            None => q.reply_err("no policy published yet").await,
            Some(l) => {
                let json = q.parameters().get(keyexprs::FORMAT_PARAM)
                    == Some(keyexprs::FORMAT_JSON);
                if json {
                    q.reply(&key, l.json).encoding(POLICY_JSON_ENCODING).await
                } else {
                    q.reply(&key, l.postcard).encoding(Policy::ENCODING).await
                }
            }
        };
        if let Err(e) = res {
            tracing::warn!("answering policy/latest failed: {e}");
        }
    }
}

/// The planning thread: plan, store as latest, publish; until the request channel closes.
fn plan_loop(
    mut planner: Planner,
    rx: Receiver<PlanRequest>,
    publisher: Publisher<'static>,
    shared: &Shared,
    keep_agent: bool,
) -> Planner {
    while let Ok(req) = rx.recv() {
        match planner.plan(req).and_then(|p| {
            Ok((
                p.version,
                p.known_fraction(),
                p.n_types,
                LatestPolicy {
                    postcard: encode(&p)?.into(),
                    json: to_json(&p)?.into(),
                },
            ))
        }) {
            Ok((version, known, n_types, latest)) => {
                *shared.latest.write().unwrap_or_else(|e| e.into_inner()) = Some(latest.clone());
                if keep_agent {
                    *shared.agent.lock().unwrap_or_else(|e| e.into_inner()) =
                        Some(planner.agent().clone());
                }
                shared
                    .known_fraction_bits
                    .store(known.to_bits(), Ordering::Release);
                shared.n_types.store(n_types as u64, Ordering::Release);
                shared.version.store(version, Ordering::Release);
                if let Err(e) = publisher.put(latest.postcard).wait() {
                    tracing::warn!("publishing policy v{version} failed: {e}");
                }
            }
            Err(e) => tracing::error!("planning failed: {e:#}"),
        }
        shared.planner_idle.store(true, Ordering::Release);
    }
    planner
}

/// The ingest thread's state.
struct IngestLoop {
    ingestor: Ingestor,
    rx: Receiver<ZBytes>,
    plan_tx: Option<Sender<PlanRequest>>,
    session: Session,
    keys: FleetKeys,
    shared: Arc<Shared>,
    args: LearnerArgs,
    started: Instant,
    env_hash: u64,
    /// `(batches, version)` at the last checkpoint.
    saved: (u64, u64),
    /// The learning-curve writer (`--curve`).
    curve: Option<crate::curve::Curve>,
}

impl IngestLoop {
    fn run(mut self, stop: &AtomicBool) -> IngestLoop {
        let publish_every = self.args.publish_every.max(1);
        let publish_interval = Duration::from_millis(self.args.publish_interval_ms);
        let ack_interval = Duration::from_millis(self.args.ack_interval_ms.max(1));
        let stats_interval = Duration::from_millis(self.args.stats_interval_ms.max(1));
        // A resumed learner plans at once (its counts are all fresh), so late joiners get a
        // policy right after a restart.
        let mut planned_at = 0;
        let mut last_plan = Instant::now()
            .checked_sub(publish_interval)
            .unwrap_or_else(Instant::now);
        let (mut last_ack, mut last_stats) = (Instant::now(), Instant::now());
        let mut stats_at = self.total();
        loop {
            match self.rx.recv_timeout(Duration::from_millis(5)) {
                Ok(payload) => self.ingest(&payload),
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => break,
            }
            if stop.load(Ordering::Acquire) {
                while let Ok(payload) = self.rx.try_recv() {
                    self.ingest(&payload);
                }
                break;
            }
            let version = self.shared.version.load(Ordering::Acquire);
            self.ingestor.set_published_version(version);
            let total = self.total();
            let fresh = total.saturating_sub(planned_at);
            let due =
                fresh >= publish_every || (fresh > 0 && last_plan.elapsed() >= publish_interval);
            if due && self.shared.planner_idle.load(Ordering::Acquire) {
                if let Err(e) = self.request_plan() {
                    tracing::error!("cannot hand counts to the planner: {e:#}");
                }
                planned_at = total;
                last_plan = Instant::now();
            }
            if last_ack.elapsed() >= ack_interval {
                last_ack = Instant::now();
                let agent = self
                    .shared
                    .agent
                    .lock()
                    .unwrap_or_else(|e| e.into_inner())
                    .clone();
                if let Err(e) = self.durable_ack(version, agent) {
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

    fn total(&self) -> u64 {
        let s = self.ingestor.state();
        s.sim_transitions + s.real_transitions
    }

    fn ingest(&mut self, payload: &ZBytes) {
        if let Err(e) = self.ingestor.ingest(&payload.to_bytes()) {
            tracing::warn!("rejected a batch: {e}");
        }
    }

    fn request_plan(&mut self) -> anyhow::Result<()> {
        let Some(tx) = &self.plan_tx else {
            return Ok(());
        };
        let s = self.ingestor.state();
        let req = PlanRequest {
            counts: SimToReal {
                prior_strength: self.args.sim_prior_strength,
                real_weight: self.args.real_weight,
            }
            .merge(&s.sim, &s.real)?,
            sim_transitions: s.sim_transitions,
            real_transitions: s.real_transitions,
        };
        self.shared.planner_idle.store(false, Ordering::Release);
        tx.send(req)
            .map_err(|_| anyhow::anyhow!("planner thread gone"))
    }

    /// Checkpoints (when configured and something changed), then sends the acks due.
    fn durable_ack(&mut self, version: u64, agent: Option<AnyLearner>) -> anyhow::Result<()> {
        if let Some(path) = &self.args.checkpoint {
            let mark = (self.ingestor.state().batches, version);
            if mark != self.saved {
                Checkpoint {
                    format: CHECKPOINT_FORMAT,
                    fleet: self.args.zenoh.fleet.clone(),
                    env_hash: self.env_hash,
                    version,
                    ingest: self.ingestor.state().clone(),
                    agent,
                }
                .save(path)
                .with_context(|| format!("writing {}", path.display()))?;
                self.saved = mark;
            }
        }
        for ack in self.ingestor.take_acks() {
            self.send_ack(&ack);
        }
        Ok(())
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
            lag: self.ingestor.lag(),
        }
    }

    fn publish_stats(&self, rate: f64) {
        let stats = self.stats(rate);
        if let Some(Err(e)) = self.curve.as_ref().map(|c| c.record(&stats)) {
            tracing::warn!("writing the learning curve failed: {e:#}");
        }
        match self.keys.stats(Role::Learner, &self.args.id) {
            Ok(key) => keyexprs::runtime::publish_stats(&self.session, &key, &stats),
            Err(e) => tracing::warn!("publishing stats failed: {e}"),
        }
    }

    fn summary(&self, version: u64) -> LearnerSummary {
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
