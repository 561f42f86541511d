//! The learner's lifetime: check the options, build or resume the ingestor and the agent,
//! open the session, wire the threads, wait for the stop, shut down in order.

use super::args::LearnerArgs;
use super::ingest_loop::{self, IngestLoop, REJECT_LOG_LINES_PER_S};
use super::resume::{resume, Resumed};
use super::serving;
use super::shared::Shared;
use crate::checkpoint::{AgentConfig, CheckpointLock};
use crate::curve::Curve;
use crate::ingest::{AckOrigin, IngestConfig};
use crate::policy_maker::{PolicyMaker, PolicyRequest};
use agents::learners::{default_known_threshold, LearnerKind, LearnerParams};
use agents::planning::ValueIteration;
use anyhow::Context;
use keyexprs::runtime::{wait_for_stop, LogBudget};
use keyexprs::{FleetKeys, RejectCounts, Role, WorkerLag};
use serde::Serialize;
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::sync::Arc;
use std::time::{Duration, Instant};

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

/// Runs the learner until SIGINT/SIGTERM or `--duration`.
/// A panic on any of its threads ends the process with
/// [`EXIT_PANIC`](keyexprs::runtime::EXIT_PANIC): a learner is never a zombie.
pub async fn run(mut args: LearnerArgs) -> anyhow::Result<LearnerSummary> {
    keyexprs::runtime::exit_on_panic();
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
    let m = match args.m {
        Some(m) if !(m.is_finite() && m > 0.0) => anyhow::bail!("--m must be positive (got {m})"),
        Some(m) => m,
        None => default_known_threshold(spec.ram.spec().n_outcomes),
    };
    let params = LearnerParams {
        m,
        // SC-Rmax's K comes from --clusters just below; the other agents have no K.
        n_types: 1,
        seed: args.agent_seed,
        exploration: args.exploration,
        likelihood: args.env.env.outcome_likelihood(),
        probe: true,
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
    let agent_config = AgentConfig {
        agent: args.agent.name().to_owned(),
        n_types: params.n_types,
        m: params.m,
        exploration: args.exploration.to_string(),
        seed: args.agent_seed,
        real_weight: args.real_weight,
        sim_prior_strength: args.sim_prior_strength,
    };
    let checkpoint = args.state.checkpoint_path(&args.zenoh.fleet, &args.id)?;
    let _lock = checkpoint
        .as_deref()
        .map(CheckpointLock::take)
        .transpose()?;
    let Resumed {
        ingestor,
        version: last_version,
        agent,
        epoch,
        store,
    } = resume(
        &args,
        checkpoint.as_deref(),
        cfg,
        &spec,
        &params,
        &agent_config,
        env_hash,
    )?;

    let session = args.zenoh.open().await.map_err(anyhow::Error::from_boxed)?;
    let shared = Arc::new(Shared::new(last_version));
    let (publisher, answering) = serving::declare(&session, &keys, &shared).await?;
    let (subscriber, queue) = ingest_loop::subscribe(&session, &keys).await?;

    // Declared last: a visible token means the subscriber and the queryable are up.
    let _token = session
        .liveliness()
        .declare_token(keys.alive(Role::Learner, &args.id)?)
        .await
        .map_err(anyhow::Error::from_boxed)?;
    let (maker_tx, maker_rx) = mpsc::channel::<PolicyRequest>();
    let maker = PolicyMaker::new(agent, last_version, args.zenoh.fleet.clone(), env_hash);
    let keep_agent = checkpoint.is_some();
    let making = serving::spawn_policy_maker(
        maker,
        maker_rx,
        publisher,
        shared.clone(),
        keep_agent,
        Duration::from_millis(args.permit_interval_ms.max(1)),
    )?;
    let curve = match &args.curve {
        Some(dir) => Some(Curve::start(&session, &keys, dir).await?),
        None => None,
    };
    let stop = Arc::new(AtomicBool::new(false));
    let ingest = IngestLoop {
        ingestor,
        queue,
        maker_tx: Some(maker_tx),
        session: session.clone(),
        keys: keys.clone(),
        shared: shared.clone(),
        args: args.clone(),
        started,
        env_hash,
        agent_config,
        ack_origin: AckOrigin {
            learner_id: args.id.clone(),
            epoch,
            durable: checkpoint.is_some(),
        },
        store,
        logged_version: last_version,
        curve,
        checkpointed_at: None,
        checkpoint_failures: 0,
        rounds_since_sync: 0,
        reject_log: LogBudget::new(REJECT_LOG_LINES_PER_S),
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
    ingest.maker_tx = None;
    let maker = making
        .join()
        .map_err(|_| anyhow::anyhow!("policy-maker thread panicked"))?;
    if let Some(store) = &mut ingest.store {
        // At shutdown a snapshot, so the next start replays nothing.
        store.request_snapshot();
    }
    ingest.durable_ack(maker.version(), Some(maker.agent().clone()))?;
    ingest.publish_stats(ingest.total() as f64 / started.elapsed().as_secs_f64());
    if let Some(c) = &ingest.curve {
        c.plot()?;
    }
    answering.abort();
    let summary = ingest.summary(maker.version());
    session.close().await.map_err(anyhow::Error::from_boxed)?;
    Ok(summary)
}
