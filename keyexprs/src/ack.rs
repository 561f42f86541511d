//! The learner's acknowledgement to one worker: per run id, the highest contiguous sequence
//! number it has ingested, and whether that is durable (in the learner's checkpoint). A sim
//! worker frees every buffered batch up to it; a robot bridge deletes journal records only
//! on a durable acknowledgement from the learner epoch it trusts.

use serde::{Deserialize, Serialize};

/// The acknowledgement sent on `ack/<worker_id>`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Ack {
    /// The wire schema version ([`crate::SCHEMA_VERSION`]); always the first field.
    pub schema_version: u16,
    /// The fleet.
    pub fleet: String,
    /// The worker it is addressed to.
    pub worker_id: String,
    /// The learner's node id.
    pub learner_id: String,
    /// The learner's epoch: drawn when a learner starts without a checkpoint and kept in its
    /// checkpoint, so it names one lineage of learned state.
    pub epoch: u64,
    /// Whether what this acknowledges is in the learner's checkpoint on disk (false for an
    /// `--ephemeral` learner).
    pub durable: bool,
    /// One entry per run of that worker the learner has seen.
    pub runs: Vec<RunAck>,
}

/// What the learner holds of one run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct RunAck {
    /// The run.
    pub run_id: u64,
    /// Every batch with `seq <= highest_contiguous_seq` is ingested (or was given up by the
    /// worker, see `low_water`).
    pub highest_contiguous_seq: u64,
    /// Transitions of this run folded into the counts so far.
    pub transitions: u64,
}
