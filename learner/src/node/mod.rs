//! The learner process: Zenoh wiring, the ingest and policy-maker threads, cadences, signals.
//!
//! Threads: Zenoh's callback only moves each transition payload into an unbounded channel
//! (it never blocks Zenoh's receive thread); the **ingest thread** drains it into the
//! [`Ingestor`](crate::Ingestor) and runs every cadence (new policy, checkpoint + ack,
//! stats); the **policy-maker thread** runs the agent's update and publishes each policy.
//! The ingest thread hands the merged counts over only when the policy maker is idle, so
//! ingestion never waits on EM.
//!
//! Cadences: a new policy after `--publish-every` new transitions or `--publish-interval-ms`,
//! whichever comes first, and only when new transitions arrived. Every `--ack-interval-ms`
//! the learner checkpoints (with `--checkpoint`) and then acknowledges, so an ack only
//! covers transitions that are on disk when checkpointing is on.

mod args;
mod ingest_loop;
mod run;
mod serving;
mod shared;

pub use args::LearnerArgs;
pub use run::{run, LearnerSummary};
