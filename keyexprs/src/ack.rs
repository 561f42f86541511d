//! The learner's acknowledgement to one worker: per run id, the highest contiguous sequence
//! number it has ingested. The worker frees every buffered batch up to it.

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
