//! The ingest core: decode, validate, de-duplicate and fold transition batches into the
//! sim and real count tables. No allocation per transition; one per new worker or run.
//!
//! A batch is checked whole before anything is folded, so a bad batch never touches the
//! counts: schema version, fleet, env-spec hash, then duplicate by `(worker, run id, seq)`,
//! then every transition's indices and reward.

mod book;
mod ingestor;
mod ledger;
mod reject;
mod state;

pub use book::{MAX_AHEAD_PER_WORKER, MAX_OPEN_RUNS, MAX_RETIRED_RUNS};
pub use ingestor::{IngestConfig, IngestOutcome, Ingestor};
pub use reject::Reject;
pub use state::{AckOrigin, IngestState, MAX_REAL_WORKERS, MAX_SIM_WORKERS};

#[cfg(test)]
mod tests;
