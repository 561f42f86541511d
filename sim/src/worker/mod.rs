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
//!   batches in a bounded [`Outbox`] (oldest dropped and counted when full), through the
//!   shared `keyexprs::runtime::BatchSender`: when a learner's liveliness token appears it
//!   resends everything unacknowledged; it also resends batches unacknowledged for
//!   `--resend-after-ms`.
//! - On SIGINT/SIGTERM it stops acting, waits up to `--drain-ms` for the last
//!   acknowledgements and prints a JSON summary line on stdout.

#![cfg(feature = "worker")]

mod actor;
mod args;
mod env;
mod outbox;
mod policy_slot;

pub use args::{WorkerArgs, WorkerSummary};
pub use env::instance;
pub use outbox::Outbox;

use actor::Actor;
use agents::hash::stream_seed;
use anyhow::Context;
use keyexprs::runtime::{
    claim_id, fetch_latest_policy, wait_for_stop, BatchSender, LearnerPresence, SenderConfig,
    ID_CLAIM_GRACE,
};
use keyexprs::{BatchStamp, FleetKeys, PolicyGate, Role, Source};
use policy_slot::PolicySlot;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Random stream of an environment instance's noise.
const NOISE_STREAM: u64 = 0;
/// Random stream of an instance's exploratory rule.
const EXPLORE_STREAM: u64 = 1;

/// Runs a sim worker until SIGINT/SIGTERM or `--duration`.
pub async fn run(args: WorkerArgs) -> anyhow::Result<WorkerSummary> {
    let started = Instant::now();
    let keys = FleetKeys::new(&args.zenoh.fleet)?;
    keyexprs::check_segment("worker id", &args.id)?;
    anyhow::ensure!(args.envs > 0, "--envs must be at least 1");
    anyhow::ensure!(args.batch > 0, "--batch must be at least 1");
    let envs = (0..args.envs)
        .map(|i| instance(&args.env, stream_seed(args.seed, i as u64, NOISE_STREAM)))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let spec = envs[0].spec().clone();
    let sizes = *spec.ram.spec();
    let slot = Arc::new(PolicySlot::new(PolicyGate {
        fleet: args.zenoh.fleet.clone(),
        env_hash: spec.fingerprint(),
        n_states: sizes.n_states,
        n_actions: sizes.n_actions,
    }));

    let session = args.zenoh.open().await.map_err(anyhow::Error::from_boxed)?;
    let _token = claim_id(&session, &keys, Role::Sim, &args.id, ID_CLAIM_GRACE).await?;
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
    let offer = |bytes: &[u8]| slot.offer(bytes);
    if let Err(e) = fetch_latest_policy(&session, &keys, Duration::from_secs(1), offer).await {
        tracing::warn!("policy/latest query failed: {e}");
    }

    let run_id = keyexprs::new_run_id();
    let stamp = BatchStamp {
        fleet: args.zenoh.fleet.clone(),
        env_hash: spec.fingerprint(),
        source: Source::Sim,
        worker_id: args.id.clone(),
        run_id,
    };
    let sender_cfg = SenderConfig {
        batch: args.batch,
        batch_age: Duration::from_millis(args.batch_ms),
        resend_after: Duration::from_millis(args.resend_after_ms),
    };
    let stop = Arc::new(AtomicBool::new(false));
    let actor_stop = stop.clone();
    let stats_key = keys.stats(Role::Sim, &args.id)?;
    let worker_args = args.clone();
    let acting = tokio::task::spawn_blocking(move || {
        let sender = match BatchSender::open(
            &session,
            &keys,
            stamp,
            Outbox::new(worker_args.resend_buffer),
            learners,
            sender_cfg,
        ) {
            Ok(s) => s,
            Err(e) => return (Err(anyhow::Error::from_boxed(e)), session),
        };
        let actor = Actor {
            run_id,
            rngs: (0..worker_args.envs)
                .map(|i| {
                    ChaCha8Rng::seed_from_u64(stream_seed(
                        worker_args.seed,
                        i as u64,
                        EXPLORE_STREAM,
                    ))
                })
                .collect(),
            envs,
            gamma: spec.task.gamma,
            n_actions: sizes.n_actions,
            sender,
            slot,
            session: session.clone(),
            stats_key,
            started,
            args: worker_args,
        };
        let summary = actor.run(&actor_stop);
        (summary, session)
    });
    wait_for_stop(args.duration).await;
    stop.store(true, Ordering::Release);
    let (summary, session) = acting.await.context("acting loop panicked")?;
    session.close().await.map_err(anyhow::Error::from_boxed)?;
    summary
}
