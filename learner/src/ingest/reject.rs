//! Validation: why a batch is refused, the checks that refuse it, and the counter of each
//! kind of refusal.

use super::IngestConfig;
use keyexprs::{FleetKeys, RejectCounts, TransitionBatch, SCHEMA_VERSION};
use thiserror::Error;

/// Why a batch was refused. Each kind has its own counter in [`RejectCounts`].
#[derive(Debug, Clone, PartialEq, Error)]
pub enum Reject {
    /// The payload does not decode.
    #[error("malformed batch: {0}")]
    Malformed(String),
    /// Another schema version.
    #[error("batch of schema version {got}, expected {SCHEMA_VERSION}")]
    WrongSchema {
        /// The version it carries.
        got: u16,
    },
    /// Drawn from another environment spec.
    #[error("batch with env-spec hash {got:#018x}, expected {expected:#018x}")]
    WrongEnvHash {
        /// The hash it carries.
        got: u64,
        /// The learner's.
        expected: u64,
    },
    /// From another fleet.
    #[error("batch of fleet {got:?}, expected {expected:?}")]
    WrongFleet {
        /// The fleet it names.
        got: String,
        /// The learner's.
        expected: String,
    },
    /// Decodes but holds a bad transition or an impossible sequence number.
    #[error("invalid batch from {worker:?}: {reason}")]
    Invalid {
        /// The sender.
        worker: String,
        /// What was wrong.
        reason: String,
    },
    /// Its source or worker id is not the one its key names: a sender may speak only for
    /// itself.
    #[error("batch on key {key:?} says it is from {claimed_source} worker {worker:?}")]
    KeyMismatch {
        /// The key it arrived on.
        key: String,
        /// The source it claims.
        claimed_source: &'static str,
        /// The worker it claims.
        worker: String,
    },
    /// A new worker id while the learner holds the most it keeps of that key class.
    #[error("batch from a new {class} worker {worker:?}: the learner already keeps {max} {class} workers")]
    WorkerCap {
        /// The new worker.
        worker: String,
        /// Its key class (`sim` or `real`).
        class: &'static str,
        /// The bound.
        max: usize,
    },
    /// A batch that would take the worker past its bound on open runs or out-of-order
    /// numbers; it is not acknowledged, so the sender sends it again later.
    #[error("batch from {worker:?} not taken yet: {reason}")]
    RunCap {
        /// The sender.
        worker: String,
        /// Which bound.
        reason: String,
    },
}

impl Reject {
    /// Adds one to this kind's counter.
    pub(super) fn count(&self, r: &mut RejectCounts) {
        match self {
            Reject::Malformed(_) => r.malformed += 1,
            Reject::WrongSchema { .. } => r.wrong_schema += 1,
            Reject::WrongEnvHash { .. } => r.wrong_env_hash += 1,
            Reject::WrongFleet { .. } => r.wrong_fleet += 1,
            Reject::Invalid { .. } => r.invalid += 1,
            Reject::KeyMismatch { .. } => r.key_mismatch += 1,
            Reject::WorkerCap { .. } => r.worker_cap += 1,
            Reject::RunCap { .. } => r.run_cap += 1,
        }
    }

    /// [`Reject::Invalid`] for `batch`'s sender.
    pub(super) fn invalid(batch: &TransitionBatch, reason: String) -> Reject {
        Reject::Invalid {
            worker: batch.worker_id.to_string(),
            reason,
        }
    }
}

/// Checks what a batch says about itself: schema version, fleet, env-spec hash, worker id.
pub(super) fn check_header(batch: &TransitionBatch, cfg: &IngestConfig) -> Result<(), Reject> {
    if batch.schema_version != SCHEMA_VERSION {
        return Err(Reject::WrongSchema {
            got: batch.schema_version,
        });
    }
    if batch.fleet != cfg.fleet {
        return Err(Reject::WrongFleet {
            got: batch.fleet.to_string(),
            expected: cfg.fleet.clone(),
        });
    }
    if batch.env_hash != cfg.env_hash {
        return Err(Reject::WrongEnvHash {
            got: batch.env_hash,
            expected: cfg.env_hash,
        });
    }
    keyexprs::check_segment("worker id", &batch.worker_id)
        .map_err(|e| Reject::invalid(batch, e.to_string()))
}

/// Checks that the batch speaks for the sender its key names: the key is this fleet's
/// `transitions/<source>/<worker_id>` with the batch's own source and worker id.
pub(super) fn check_key(batch: &TransitionBatch, key: &str) -> Result<(), Reject> {
    let claimed = (batch.fleet.as_ref(), batch.source, batch.worker_id.as_ref());
    if FleetKeys::transitions_sender(key) == Some(claimed) {
        return Ok(());
    }
    Err(Reject::KeyMismatch {
        key: key.to_owned(),
        claimed_source: batch.source.as_str(),
        worker: batch.worker_id.to_string(),
    })
}

/// Checks the sequence arithmetic a batch asks for: `seq` and `low_water` below `u64::MAX`
/// (so `seq + 1` never wraps) and `low_water <= seq + 1`. A sender holds every batch it has
/// not been acknowledged, so while it sends `seq` its lowest held number is at most `seq`;
/// `seq + 1` is the most a batch may settle.
pub(super) fn check_sequence(batch: &TransitionBatch) -> Result<(), Reject> {
    let reason = if batch.seq == u64::MAX || batch.low_water == u64::MAX {
        "seq or low_water at u64::MAX"
    } else if batch.low_water > batch.seq + 1 {
        "low_water past seq + 1"
    } else {
        return Ok(());
    };
    Err(Reject::invalid(
        batch,
        format!(
            "{reason} (seq {}, low_water {})",
            batch.seq, batch.low_water
        ),
    ))
}

/// Checks every transition of a batch against the model's sizes.
pub(super) fn check_transitions(batch: &TransitionBatch, cfg: &IngestConfig) -> Result<(), Reject> {
    // The slow per-transition check runs only on a bad batch, for the message.
    if batch.transitions.all_valid(&cfg.spec) {
        return Ok(());
    }
    let first_bad = batch
        .transitions
        .iter()
        .find_map(|t| t.validate(&cfg.spec).err())
        .map_or_else(
            || "a transition failed validation".to_owned(),
            |e| e.to_string(),
        );
    Err(Reject::invalid(batch, first_bad))
}
