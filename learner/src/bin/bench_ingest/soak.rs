//! Phase 2, the learner soak: the real learner node ([`learner::run`], SC-Rmax by default,
//! EM and planning on its own cadence) in a child process, fed by the workers, each with its
//! own run id and consecutive sequence numbers and at most `--window` unacknowledged batches
//! in flight (the learner's acks are the flow control, so its queue stays bounded while it
//! is saturated). The rate is read from the learner's own stats (transitions folded over its
//! uptime) after `--warmup-seconds`. The latency: the learner's session timestamps each
//! policy put (Zenoh HLC, same host so clocks agree) and each worker takes `now - timestamp`
//! once the policy is decoded. The learner's VmRSS is read from `/proc/<pid>/status`.

use crate::child::{spawn_learner, LearnerChild};
use crate::host::rss_mb;
use crate::latency::LatencyHistogram;
use crate::workers::{
    close_workers, next_json, open_workers, start_publishing, stop_publishing, wait_alive,
    watch_after_warmup, Probe,
};
use crate::{BenchArgs, CHILD_TIMEOUT, FLEET, LEARNER_ID};
use anyhow::{ensure, Context};
use indicatif::{ProgressBar, ProgressStyle};
use keyexprs::{FleetKeys, LearnerStats, Role};
use serde::Deserialize;
use std::path::Path;
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::Instant;

/// What the learner soak measured.
pub struct SoakFigures {
    pub transitions_per_s: f64,
    pub window_s: f64,
    pub policies_published: u64,
    pub latencies: LatencyHistogram,
    pub untimestamped: u64,
    pub rss_idle_mb: f64,
    pub rss_start_mb: f64,
    pub rss_end_mb: f64,
    pub rss_max_mb: f64,
    pub final_policy_version: u64,
    pub published: u64,
}

/// The learner summary as printed (the fields the bench checks).
#[derive(Deserialize)]
struct PrintedSummary {
    policy_version: u64,
    sim_transitions: u64,
    duplicates: u64,
    rejected: keyexprs::RejectCounts,
}

/// Phase 2: the learner child fed by the workers.
pub async fn learner_soak(a: &BenchArgs, env_hash: u64, dir: &Path) -> anyhow::Result<SoakFigures> {
    let keys = FleetKeys::new(FLEET)?;
    let soak_s = a.minutes * 60.0;
    let backstop = a.warmup_seconds + soak_s + 2.0 * CHILD_TIMEOUT.as_secs_f64();
    let LearnerChild {
        proc: mut child,
        endpoint,
    } = spawn_learner(dir, backstop, a.ack_interval_ms, &["--ephemeral"])?;
    let probe = Arc::new(Probe::new());
    let workers = open_workers(a.workers, &endpoint, a.batch, env_hash, &probe).await?;
    let monitor = &workers[0].session;
    wait_alive(monitor, &keys.alive(Role::Learner, LEARNER_ID)?).await?;
    let rss_idle_mb = rss_mb(child.pid())?;
    let threads = start_publishing(&workers, Some(a.window), &probe);
    let stats_key = keys.stats(Role::Learner, LEARNER_ID)?;
    let stats = watch_after_warmup(monitor, a.warmup_seconds, stats_key).await?;
    let first: LearnerStats = next_json(&stats).await?;
    probe.recording.store(true, Ordering::Release);
    let rss_start_mb = rss_mb(child.pid())?;
    let mut rss_max_mb = rss_start_mb;
    let bar = ProgressBar::new((soak_s * 1e3) as u64).with_style(ProgressStyle::with_template(
        "soak {bar:40} {elapsed}/{duration} {msg}",
    )?);
    let started = Instant::now();
    let mut last = first.clone();
    while started.elapsed().as_secs_f64() < soak_s {
        last = next_json(&stats).await?;
        rss_max_mb = rss_max_mb.max(rss_mb(child.pid())?);
        bar.set_position(started.elapsed().as_millis() as u64);
        bar.set_message(format!(
            "{:.1} M transitions/s, policy v{}, RSS {:.1} MiB",
            last.transitions_per_s / 1e6,
            last.policy_version,
            rss_mb(child.pid())?
        ));
    }
    bar.finish_and_clear();
    probe.recording.store(false, Ordering::Release);
    let rss_end_mb = rss_mb(child.pid())?;
    let end = last;
    let published = stop_publishing(&probe, threads)?;

    // Everything published must be folded, once.
    let deadline = Instant::now() + CHILD_TIMEOUT;
    let mut latest = end.clone();
    while latest.sim_transitions < published {
        ensure!(
            Instant::now() < deadline,
            "learner folded {} of {published} transitions",
            latest.sim_transitions
        );
        latest = next_json(&stats).await?;
    }
    drop(stats);
    let status = child
        .stop(CHILD_TIMEOUT)
        .with_context(|| format!("the learner did not stop within {CHILD_TIMEOUT:?}"))?;
    ensure!(status.success(), "the learner exited with {status}");
    close_workers(workers).await?;
    let summary: PrintedSummary = serde_json::from_str(
        child
            .stdout_lines()
            .last()
            .context("the learner printed no summary")?,
    )?;
    ensure!(
        summary.sim_transitions == published
            && summary.duplicates == 0
            && summary.rejected.total() == 0,
        "learner folded {} of {published} transitions, {} duplicates, {:?} rejected",
        summary.sim_transitions,
        summary.duplicates,
        summary.rejected
    );
    let latencies = std::mem::replace(
        &mut *probe.latencies.lock().unwrap_or_else(|e| e.into_inner()),
        LatencyHistogram::new(),
    );
    let window_s = end.uptime_s - first.uptime_s;
    Ok(SoakFigures {
        transitions_per_s: (end.sim_transitions - first.sim_transitions) as f64 / window_s,
        window_s,
        policies_published: end.policy_version - first.policy_version,
        final_policy_version: summary.policy_version,
        latencies,
        untimestamped: probe.untimestamped.load(Ordering::Relaxed),
        rss_idle_mb,
        rss_start_mb,
        rss_end_mb,
        rss_max_mb,
        published,
    })
}
