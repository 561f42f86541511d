//! # keyexprs: the snake-rl wire contract
//!
//! The only crate that names a Zenoh key or defines a wire message. Other crates build keys
//! with [`FleetKeys`] and encode with [`encode`]/[`decode`]; a client in another language
//! needs only the key layout (see [`FleetKeys`]) and the JSON views (the field names of
//! [`Policy`], [`LearnerStats`], [`WorkerStats`], [`BridgeStats`], [`EStop`], [`PoseMsg`]).
//!
//! The contract is this crate's root and depends on serde, postcard and the core's data
//! types only. The Zenoh runtime that every process shares is [`runtime`], behind the
//! default `runtime` feature: `default-features = false` gives the contract alone.

mod ack;
mod batch;
mod codec;
mod keys;
mod policy;
mod robot;
mod stats;
mod upgrade;

#[cfg(feature = "runtime")]
pub mod runtime;

pub use ack::{Ack, RunAck};
pub use batch::{BatchStamp, PackedTransitions, TransitionBatch, TRANSITION_BYTES};
pub use codec::{
    decode, encode, from_json, to_json, CodecError, WireMessage, POLICY_JSON_ENCODING,
    SCHEMA_VERSION, STATS_ENCODING,
};
pub use keys::{
    check_segment, BadName, FleetKeys, Role, Source, FORMAT_JSON, FORMAT_PARAM, KEY_VERSION, ROOT,
};
pub use policy::{Policy, PolicyGate, PolicyRejection};
pub use robot::{
    BridgeStats, EStop, JitterStats, JournalStats, PoseMsg, SafetyState, ESTOP_ENCODING,
    POSE_ENCODING,
};
pub use stats::{LearnerStats, RejectCounts, WorkerLag, WorkerStats};
pub use upgrade::{upgrade_batch, TransitionBatchV1, TRANSITION_BYTES_V1};

/// Milliseconds since the Unix epoch on this machine's clock (0 before 1970).
pub fn unix_ms() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as u64)
}

/// A fresh learner epoch ([`Ack::epoch`]): milliseconds since the Unix epoch in the high 48
/// bits and 16 random bits, so that epochs order by creation; a robot bridge trusts only the
/// newest epoch of its learner.
pub fn new_epoch() -> u64 {
    (unix_ms() << 16) | (new_run_id() & 0xffff)
}

/// A fresh random run id for this process (sequence numbers restart with it).
pub fn new_run_id() -> u64 {
    use std::hash::BuildHasher;
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos())
        .unwrap_or(0);
    std::collections::hash_map::RandomState::new().hash_one((std::process::id(), nanos))
}
