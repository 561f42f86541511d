//! # learner: one model from every worker's transitions
//!
//! The learner process subscribes to `snake/<fleet>/v1/transitions/**`, folds every batch
//! into the sim and real count tables ([`ingest`]), hands their weighted merge to the agent
//! on a cadence ([`plan`]), publishes each new versioned policy, answers `policy/latest`,
//! acknowledges what it holds, and checkpoints ([`checkpoint`]) so that a restart resumes
//! the version sequence, the counts and the de-duplication state ([`node`]).
//!
//! [`Ingestor::ingest`] is the whole per-batch path (decode, validate, de-duplicate, fold)
//! as a library call, for the ingest benchmark.

pub mod checkpoint;
pub mod curve;
pub mod ingest;
pub mod ledger;
pub mod node;
pub mod plan;
pub mod sim_to_real;

pub use checkpoint::Checkpoint;
pub use ingest::{IngestConfig, IngestOutcome, IngestState, Ingestor, Reject};
pub use node::{run, LearnerArgs, LearnerSummary};
pub use plan::{PlanRequest, Planner};
