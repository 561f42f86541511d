//! Phase 5, durability: a durable learner child (its state directory in the bench's
//! temporary directory, the default 500 ms ack cadence) on the snake, fed by one worker at
//! `--snake-rate` snake transitions a second, each with a relocation. Measures the bytes
//! the learner writes for durability (snapshots and the ingest log, from its stats) per hour
//! of that training, beside what writing its whole state at every round would cost (the
//! size of its snapshot, twice a second).

use crate::child::{spawn_learner, LearnerChild};
use crate::ingest_core::relocation_batches;
use crate::workers::{next_json, wait_alive, watch_after_warmup, Probe, Worker};
use crate::{BenchArgs, CHILD_TIMEOUT, LEARNER_ID};
use agents::envs::{EnvArgs, EnvKind};
use anyhow::{ensure, Context};
use keyexprs::{FleetKeys, LearnerStats, Role};
use std::path::Path;
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::Instant;

/// The learner's default ack (and durability) cadence, ms.
const ACK_INTERVAL_MS: u64 = 500;
/// Transitions per batch of the snake worker (a sim worker's default batch).
const SNAKE_BATCH: usize = 64;

/// What the durability phase measured.
pub struct DurabilityFigures {
    pub window_s: f64,
    pub transitions: u64,
    pub bytes_written: u64,
    pub bytes_per_hour: f64,
    pub snapshot_bytes: u64,
    pub whole_state_bytes_per_hour: f64,
}

/// Phase 5: the durable learner on the snake at `--snake-rate`.
pub async fn durability(a: &BenchArgs, dir: &Path) -> anyhow::Result<DurabilityFigures> {
    let keys = FleetKeys::new(crate::FLEET)?;
    let snake = EnvArgs {
        env: EnvKind::Snake,
        ..EnvArgs::default()
    }
    .spec()?;
    let state = dir.join("durable-state");
    let state_arg = state.display().to_string();
    let backstop = a.warmup_seconds + a.durability_seconds + 2.0 * CHILD_TIMEOUT.as_secs_f64();
    let LearnerChild {
        proc: mut child,
        endpoint,
    } = spawn_learner(
        dir,
        backstop,
        ACK_INTERVAL_MS,
        &["--env", "snake", "--state-dir", &state_arg],
    )?;
    let probe = Arc::new(Probe::new());
    let pool = relocation_batches(&snake, SNAKE_BATCH);
    let worker = Arc::new(Worker::open(0, &endpoint, pool, snake.fingerprint(), &probe).await?);
    wait_alive(&worker.session, &keys.alive(Role::Learner, LEARNER_ID)?).await?;
    let publishing = {
        let (w, probe, rate) = (worker.clone(), probe.clone(), a.snake_rate);
        std::thread::spawn(move || w.publish(None, Some(rate), &probe))
    };
    let stats_key = keys.stats(Role::Learner, LEARNER_ID)?;
    let stats = watch_after_warmup(&worker.session, a.warmup_seconds, stats_key).await?;
    let first: LearnerStats = next_json(&stats).await?;
    let started = Instant::now();
    let mut last = first.clone();
    while started.elapsed().as_secs_f64() < a.durability_seconds {
        last = next_json(&stats).await?;
    }
    probe.stop.store(true, Ordering::Release);
    publishing
        .join()
        .map_err(|_| anyhow::anyhow!("the snake worker panicked"))??;
    drop(stats);
    let status = child
        .stop(CHILD_TIMEOUT)
        .with_context(|| format!("the learner did not stop within {CHILD_TIMEOUT:?}"))?;
    ensure!(status.success(), "the learner exited with {status}");
    let snapshot_bytes = std::fs::metadata(state.join(learner::CHECKPOINT_FILE))?.len();
    let window_s = last.uptime_s - first.uptime_s;
    let bytes_written = last.checkpoint_bytes_written - first.checkpoint_bytes_written;
    ensure!(
        last.checkpoint_failures == 0,
        "{} checkpoint failures",
        last.checkpoint_failures
    );
    Ok(DurabilityFigures {
        window_s,
        transitions: last.sim_transitions - first.sim_transitions,
        bytes_written,
        bytes_per_hour: bytes_written as f64 / window_s * 3600.0,
        snapshot_bytes,
        whole_state_bytes_per_hour: snapshot_bytes as f64 * 3600.0 * 1000.0
            / ACK_INTERVAL_MS as f64,
    })
}
