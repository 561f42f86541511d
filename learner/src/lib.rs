//! # learner: one model from every worker's transitions
//!
//! The learner process subscribes to `snake/<fleet>/v1/transitions/**`, folds every batch
//! into the sim and real count tables ([`Ingestor`]), hands their merge to the agent on a
//! cadence ([`PolicyMaker`]), publishes each new versioned policy, answers `policy/latest`,
//! acknowledges what it holds, and checkpoints ([`Checkpoint`]) so that a restart resumes
//! the version sequence, the counts and the de-duplication state ([`run`]).
//!
//! [`Ingestor::ingest`] is the whole per-batch path (decode, validate, de-duplicate, fold)
//! as a library call, for the ingest benchmark.

pub mod checkpoint;
pub mod curve;
mod ingest;
mod node;
mod policy_maker;

pub use checkpoint::Checkpoint;
pub use ingest::{
    AckOrigin, IngestConfig, IngestOutcome, IngestState, Ingestor, Reject, MAX_AHEAD_PER_WORKER,
    MAX_OPEN_RUNS, MAX_REAL_WORKERS, MAX_RETIRED_RUNS, MAX_SIM_WORKERS,
};
pub use node::{run, LearnerArgs, LearnerSummary, StateArgs, CHECKPOINT_FILE};
pub use policy_maker::{PolicyMaker, PolicyRequest};
