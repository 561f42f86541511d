//! The ingest core: decode, validate, de-duplicate and fold transition batches into the
//! sim and real count tables. No allocation per transition; one per new worker or run.
//!
//! A batch is checked whole before anything is folded, so a bad batch never touches the
//! counts: schema version, fleet, env-spec hash, then duplicate by `(worker, run id, seq)`,
//! then every transition's indices and reward.

mod ingestor;
mod ledger;
mod reject;
mod state;

pub use ingestor::{IngestConfig, IngestOutcome, Ingestor};
pub use reject::Reject;
pub use state::IngestState;

#[cfg(test)]
mod tests;
