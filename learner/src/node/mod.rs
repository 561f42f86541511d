//! The learner process: Zenoh wiring, the ingest and policy-maker threads, cadences, signals.
//!
//! Threads: Zenoh's callback only moves each transition payload into a queue bounded by
//! bytes (it waits only while that is full, which pushes back on the senders); the
//! **ingest thread** drains it into the
//! [`Ingestor`](crate::Ingestor) and runs every cadence (new policy, checkpoint + ack,
//! stats); the **policy-maker thread** runs the agent's update and publishes each policy.
//! The ingest thread hands the merged counts over only when the policy maker is idle, so
//! ingestion never waits on EM. A panic on any thread ends the process (exit status
//! [`EXIT_PANIC`](keyexprs::runtime::EXIT_PANIC)), so its liveliness token goes with it.
//!
//! Cadences: a new policy after `--publish-every` new transitions or `--publish-interval-ms`,
//! whichever comes first, and only when new transitions arrived. Every `--ack-interval-ms`
//! the learner checkpoints (unless `--ephemeral`) and then acknowledges, so an ack only
//! covers transitions that are on disk; each ack names the learner, its epoch and whether it
//! is durable. After
//! `--permit-interval-ms` without a new policy the policy maker re-issues the latest one,
//! freshly stamped: the robot bridge's dead-man permit (it acts only on a policy issued
//! within its `policy_max_age_s`).

mod args;
mod ingest_loop;
mod queue;
mod resume;
mod run;
mod serving;
mod shared;

pub use args::{LearnerArgs, StateArgs, CHECKPOINT_FILE};
pub use run::{run, LearnerSummary};
