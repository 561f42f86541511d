//! The periodic stats every node publishes as JSON on `stats/<role>/<id>`.

use serde::{Deserialize, Serialize};

/// Why the learner refused batches, one counter per kind.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct RejectCounts {
    /// Payloads that do not decode.
    pub malformed: u64,
    /// Payloads of another schema version.
    pub wrong_schema: u64,
    /// Batches drawn from another environment spec.
    pub wrong_env_hash: u64,
    /// Batches of another fleet.
    pub wrong_fleet: u64,
    /// Batches that decode but hold out-of-range indices, non-finite rewards or impossible
    /// sequence numbers.
    pub invalid: u64,
    /// Batches whose source or worker id disagrees with the key they arrived on.
    #[serde(default)]
    pub key_mismatch: u64,
    /// Batches of a new worker id past the learner's bound on worker ids of their key class.
    #[serde(default)]
    pub worker_cap: u64,
    /// Batches of a worker past its bound on open runs or out-of-order batch numbers (not
    /// acknowledged: the sender sends them again).
    #[serde(default)]
    pub run_cap: u64,
}

impl RejectCounts {
    /// All rejections.
    pub fn total(&self) -> u64 {
        self.malformed
            + self.wrong_schema
            + self.wrong_env_hash
            + self.wrong_fleet
            + self.invalid
            + self.key_mismatch
            + self.worker_cap
            + self.run_cap
    }
}

/// How stale the policies are that one worker acts on: `published - acted` at ingest.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WorkerLag {
    /// The worker.
    pub worker_id: String,
    /// Batches ingested from it.
    pub batches: u64,
    /// Smallest lag seen (in policy versions).
    pub min: u64,
    /// Mean lag.
    pub mean: f64,
    /// Largest lag seen.
    pub max: u64,
}

/// The learner's stats.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LearnerStats {
    /// The learner's node id.
    pub id: String,
    /// Which agent runs.
    pub agent: String,
    /// Seconds since start.
    pub uptime_s: f64,
    /// The last published policy version.
    pub policy_version: u64,
    /// Sim transitions in the counts.
    pub sim_transitions: u64,
    /// Real transitions in the counts.
    pub real_transitions: u64,
    /// Ingest rate over the last stats period.
    pub transitions_per_s: f64,
    /// Mean known-ness of the last policy.
    pub known_fraction: f64,
    /// Types in the last model.
    pub n_types: u32,
    /// Batches ingested.
    pub batches: u64,
    /// Batches dropped as duplicates.
    pub duplicates: u64,
    /// Batches refused, by kind.
    pub rejected: RejectCounts,
    /// Runs retired to keep a worker within its bound on open runs.
    #[serde(default)]
    pub retired_runs: u64,
    /// Retired runs forgotten past a worker's bound on remembered runs.
    #[serde(default)]
    pub forgotten_runs: u64,
    /// Per-worker policy lag.
    pub lag: Vec<WorkerLag>,
    /// Health: seconds since the checkpoint was last known current, written or unchanged
    /// (`None`: not checkpointing, or no checkpoint written yet).
    #[serde(default)]
    pub checkpoint_age_s: Option<f64>,
    /// Health: checkpoint writes that failed (acknowledgements are held back meanwhile).
    #[serde(default)]
    pub checkpoint_failures: u64,
    /// Bytes the learner wrote for durability (snapshots and the ingest log) since it started.
    #[serde(default)]
    pub checkpoint_bytes_written: u64,
    /// Health: whether the policy-maker (planner) thread runs.
    #[serde(default)]
    pub planner_alive: bool,
    /// Health: seconds since the last policy was made (`None`: none yet).
    #[serde(default)]
    pub last_plan_age_s: Option<f64>,
    /// Health: how long the last policy's update and plan took, in seconds.
    #[serde(default)]
    pub last_plan_s: Option<f64>,
    /// How often the learner publishes these stats, in seconds (`None`: a learner before
    /// this field): a watcher calls them stale after a few periods without one.
    #[serde(default)]
    pub stats_interval_s: Option<f64>,
}

/// A sim worker's (or the robot bridge's) stats.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WorkerStats {
    /// The worker id.
    pub id: String,
    /// The environment it runs (`grid`, `snake`).
    pub env: String,
    /// Environments in the process.
    pub n_envs: u32,
    /// The policy version it acts on (0: exploratory rule).
    pub policy_version: u64,
    /// Transitions generated.
    pub transitions: u64,
    /// Batches sent (first sends).
    pub batches_sent: u64,
    /// Batches sent again after no acknowledgement.
    pub batches_resent: u64,
    /// Transitions the learner acknowledged.
    pub acked_transitions: u64,
    /// Batches held for a possible resend.
    pub buffered_batches: u64,
    /// Batches dropped from the full resend buffer (never acknowledged).
    pub dropped_batches: u64,
    /// Transitions in those batches.
    pub dropped_transitions: u64,
    /// Episodes finished.
    pub episodes: u64,
    /// Mean discounted return `sum_t gamma^t r_t` of the recent episodes (0 before the first).
    pub mean_return: f64,
    /// Whether a learner's liveliness token is visible.
    pub learner_alive: bool,
}
