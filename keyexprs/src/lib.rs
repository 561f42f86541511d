//! # keyexprs: the snake-rl wire contract
//!
//! The only crate that names a Zenoh key or defines a wire message. Other crates build keys
//! with [`FleetKeys`] and encode with [`encode`]/[`decode`]; a client in another language
//! needs only the key layout in [`keys`] and the JSON views (the field names of [`Policy`],
//! [`LearnerStats`], [`WorkerStats`]).
//!
//! - [`keys`]: the key expressions; [`batch`]: transitions; [`policy`]; [`ack`]; [`stats`].
//! - [`codec`]: postcard with a schema version and encoding strings, JSON views.
//! - [`session`]: the shared `--connect/--listen/--mode/--zenoh-config` options.
//! - [`latest`]: the `policy/latest` query of a late joiner or a tool.

pub mod ack;
pub mod batch;
pub mod codec;
pub mod keys;
pub mod latest;
pub mod logging;
pub mod policy;
pub mod presence;
pub mod robot;
pub mod session;
pub mod stats;

pub use ack::{Ack, RunAck};
pub use batch::{PackedTransitions, TransitionBatch, TRANSITION_BYTES};
pub use codec::{
    decode, encode, from_json, to_json, CodecError, WireMessage, POLICY_JSON_ENCODING,
    SCHEMA_VERSION, STATS_ENCODING,
};
pub use keys::{check_segment, BadName, FleetKeys, Role, Source};
pub use policy::Policy;
pub use session::{Mode, ZenohArgs};
pub use stats::{LearnerStats, RejectCounts, WorkerLag, WorkerStats};

/// The environment-spec hash carried by every batch and policy: [`agents::EnvSpec::fingerprint`]
/// (FNV-1a over the spec's name, relocation tables and task).
pub fn env_hash(spec: &agents::EnvSpec) -> u64 {
    spec.fingerprint()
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
