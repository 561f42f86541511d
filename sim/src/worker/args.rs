//! The options and the summary line of `sim-worker`.

use agents::envs::EnvArgs;
use clap::Args;
use keyexprs::runtime::ZenohArgs;
use keyexprs::WorkerStats;
use serde::Serialize;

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
    /// Steps per second of each environment (0: as fast as it goes). An environment slower
    /// than this steps as fast as it can; it never builds a backlog to catch up.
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
