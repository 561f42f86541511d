//! Phase 4, the hostile flood: a fresh learner child, one legitimate worker publishing under
//! ack-window flow control, and one hostile Zenoh session that puts well-formed
//! one-transition batches, each on the key of the worker it names (as a fleet without an ACL
//! lets it): the first half each from a fresh worker id, the second half from the first
//! [`REUSED_IDS`] of those ids, each of a fresh run. So `--flood` fresh run ids, and half as
//! many fresh worker ids, all from one sender. Measures the learner's RSS before and after
//! the flood, and the legitimate worker's acknowledged rate before and during it.

use crate::child::{spawn_learner, LearnerChild};
use crate::host::rss_mb;
use crate::workers::{
    close_workers, grid_batches, next_json, open_workers, start_publishing, stop_publishing,
    wait_alive, watch_after_warmup, Probe, StatsSubscriber,
};
use crate::{BenchArgs, CHILD_TIMEOUT, FLEET, LEARNER_ID};
use anyhow::{ensure, Context};
use keyexprs::{
    encode, BatchStamp, FleetKeys, LearnerStats, Role, Source, TransitionBatch, WireMessage,
};
use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant};
use zenoh::qos::CongestionControl;
use zenoh::{Session, Wait};

/// Worker ids the second half of the flood reuses (each with fresh runs).
pub const REUSED_IDS: u64 = 512;
/// The stated bound on the learner's RSS growth over the flood, MiB. Its per-sender state is
/// a few MiB at most (`learner::MAX_SIM_WORKERS` books of at most `learner::MAX_OPEN_RUNS`
/// open and `learner::MAX_RETIRED_RUNS` retired runs), its ingest queue at most 64 MiB of
/// charged bytes. What the learner grows by beyond its state scales with the ack cadence
/// (acks to a thousand flood workers every 5 ms here; the learner's default is 500 ms), so
/// the bound leaves room for the allocator and Zenoh's buffers.
pub const RSS_GROWTH_BOUND_MB: f64 = 96.0;
/// How long the legitimate rate is measured before the flood.
const BASELINE: Duration = Duration::from_secs(3);

/// What the flood measured.
pub struct FloodFigures {
    pub flood_batches: u64,
    pub flood_s: f64,
    pub rss_before_mb: f64,
    pub rss_after_mb: f64,
    pub rss_max_mb: f64,
    pub legit_before_per_s: f64,
    pub legit_during_per_s: f64,
    /// The learner's stats once every batch is accounted for.
    pub end: LearnerStats,
}

/// Phase 4: the learner child, one legitimate worker, one flooding session.
pub async fn hostile_flood(
    a: &BenchArgs,
    env_hash: u64,
    dir: &Path,
) -> anyhow::Result<FloodFigures> {
    let keys = FleetKeys::new(FLEET)?;
    let backstop = 600.0 + 2.0 * CHILD_TIMEOUT.as_secs_f64();
    let LearnerChild {
        proc: mut child,
        endpoint,
    } = spawn_learner(dir, backstop, a.ack_interval_ms, &["--ephemeral"])?;
    let probe = Arc::new(Probe::new());
    let workers = open_workers(1, &endpoint, a.batch, env_hash, &probe).await?;
    let legit = workers[0].clone();
    wait_alive(&legit.session, &keys.alive(Role::Learner, LEARNER_ID)?).await?;
    let threads = start_publishing(&workers, Some(a.window), &probe);
    let stats_key = keys.stats(Role::Learner, LEARNER_ID)?;
    let stats = watch_after_warmup(&legit.session, a.warmup_seconds, stats_key).await?;

    let (acked0, t0) = (legit.acked_batches(), Instant::now());
    tokio::time::sleep(BASELINE).await;
    let legit_before_per_s = per_s(legit.acked_batches() - acked0, t0, a.batch);
    let rss_before_mb = rss_mb(child.pid())?;

    let hostile = keyexprs::runtime::ZenohArgs::connecting_to(FLEET, &endpoint)
        .open()
        .await
        .map_err(anyhow::Error::from_boxed)?;
    let (acked1, t1) = (legit.acked_batches(), Instant::now());
    let flooding = {
        let (hostile, n) = (hostile.clone(), a.flood);
        tokio::task::spawn_blocking(move || flood(&hostile, n, env_hash))
    };
    let mut rss_max_mb = rss_before_mb;
    while !flooding.is_finished() {
        tokio::time::sleep(Duration::from_millis(100)).await;
        rss_max_mb = rss_max_mb.max(rss_mb(child.pid())?);
    }
    flooding.await??;
    let flood_s = t1.elapsed().as_secs_f64();
    let legit_during_per_s = per_s(legit.acked_batches() - acked1, t1, a.batch);
    hostile.close().await.map_err(anyhow::Error::from_boxed)?;

    let legit_sent = stop_publishing(&probe, threads)? / a.batch as u64;
    let end = accounted(&stats, legit_sent + a.flood).await?;
    let rss_after_mb = rss_mb(child.pid())?;
    rss_max_mb = rss_max_mb.max(rss_after_mb);
    drop(stats);
    let status = child
        .stop(CHILD_TIMEOUT)
        .with_context(|| format!("the learner did not stop within {CHILD_TIMEOUT:?}"))?;
    ensure!(status.success(), "the learner exited with {status}");
    drop(legit);
    close_workers(workers).await?;
    Ok(FloodFigures {
        flood_batches: a.flood,
        flood_s,
        rss_before_mb,
        rss_after_mb,
        rss_max_mb,
        legit_before_per_s,
        legit_during_per_s,
        end,
    })
}

/// Transitions per second of `batches` batches since `since`.
fn per_s(batches: u64, since: Instant, batch: usize) -> f64 {
    (batches * batch as u64) as f64 / since.elapsed().as_secs_f64()
}

/// Puts the `n` flood batches (see the module docs), blocking when the learner pushes back.
fn flood(session: &Session, n: u64, env_hash: u64) -> anyhow::Result<()> {
    let keys = FleetKeys::new(FLEET)?;
    let one = grid_batches(99, 1)?.swap_remove(0);
    for i in 0..n {
        let id = if i < n / 2 {
            i
        } else {
            (i - n / 2) % REUSED_IDS
        };
        let worker_id = format!("flood-{id}");
        let stamp = BatchStamp {
            fleet: FLEET.into(),
            env_hash,
            source: Source::Sim,
            worker_id: worker_id.clone(),
            run_id: i,
        };
        session
            .put(
                keys.transitions(Source::Sim, &worker_id)?,
                encode(&stamp.batch(0, 0, 0, one.view()))?,
            )
            .encoding(TransitionBatch::ENCODING)
            .congestion_control(CongestionControl::Block)
            .wait()
            .map_err(anyhow::Error::from_boxed)?;
    }
    Ok(())
}

/// Waits (bounded) until the learner's stats account for `batches` batches: folded,
/// duplicate or rejected.
async fn accounted(stats: &StatsSubscriber, batches: u64) -> anyhow::Result<LearnerStats> {
    let deadline = Instant::now() + CHILD_TIMEOUT;
    loop {
        let s: LearnerStats = next_json(stats).await?;
        let seen = s.batches + s.duplicates + s.rejected.total();
        if seen >= batches {
            return Ok(s);
        }
        ensure!(
            Instant::now() < deadline,
            "the learner accounts for {seen} of {batches} batches"
        );
    }
}
