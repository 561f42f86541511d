//! Postcard codecs of the wire messages, each with an explicit encoding string, and the JSON
//! views. Every message starts with its schema version (a postcard varint), so a receiver
//! tells a payload of another version apart from a malformed one before decoding the rest.

use crate::{Ack, Policy, TransitionBatch};
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// The schema version of every message on the `v1` keys. Version 2 added the body's
/// displacement and the wall-contact flag to every packed transition
/// ([`crate::TRANSITION_BYTES`]); version 3 the off-cell flag; version 4 the learner id,
/// epoch and durability of every [`Ack`] (batches unchanged). A payload of another version
/// is refused as [`CodecError::WrongSchema`] (a journaled batch is upgraded first:
/// [`crate::upgrade_batch`]).
pub const SCHEMA_VERSION: u16 = 4;

/// Encoding string of [`TransitionBatch`] payloads.
pub const TRANSITIONS_ENCODING: &str =
    "application/octet-stream;snake-rl/TransitionBatch/postcard/v4";
/// Encoding string of postcard [`Policy`] payloads.
pub const POLICY_ENCODING: &str = "application/octet-stream;snake-rl/Policy/postcard/v4";
/// Encoding string of [`Ack`] payloads.
pub const ACK_ENCODING: &str = "application/octet-stream;snake-rl/Ack/postcard/v4";
/// Encoding string of the JSON policy (`policy/latest?format=json`).
pub const POLICY_JSON_ENCODING: &str = "application/json;snake-rl/Policy/v4";
/// Encoding string of the JSON stats.
pub const STATS_ENCODING: &str = "application/json;snake-rl/Stats/v1";

/// Why a payload could not be read.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum CodecError {
    /// The bytes do not decode as the expected message.
    #[error("malformed payload: {0}")]
    Malformed(String),
    /// The payload carries another schema version.
    #[error("schema version {got}, expected {expected}")]
    WrongSchema {
        /// The version the payload carries.
        got: u16,
        /// [`SCHEMA_VERSION`].
        expected: u16,
    },
}

/// A postcard wire message and its encoding string.
pub trait WireMessage: Serialize {
    /// The encoding string to publish it with.
    const ENCODING: &'static str;
}

impl WireMessage for TransitionBatch<'_> {
    const ENCODING: &'static str = TRANSITIONS_ENCODING;
}

impl WireMessage for Policy {
    const ENCODING: &'static str = POLICY_ENCODING;
}

impl WireMessage for Ack {
    const ENCODING: &'static str = ACK_ENCODING;
}

/// Encodes a message as postcard.
pub fn encode<T: WireMessage>(msg: &T) -> Result<Vec<u8>, CodecError> {
    postcard::to_allocvec(msg).map_err(|e| CodecError::Malformed(e.to_string()))
}

/// Decodes a postcard message, borrowing from `bytes` where the type allows. Checks the
/// schema version first and refuses trailing bytes.
pub fn decode<'a, T: WireMessage + Deserialize<'a>>(bytes: &'a [u8]) -> Result<T, CodecError> {
    let version = schema_version(bytes)?;
    if version != SCHEMA_VERSION {
        return Err(CodecError::WrongSchema {
            got: version,
            expected: SCHEMA_VERSION,
        });
    }
    let (msg, rest) =
        postcard::take_from_bytes::<T>(bytes).map_err(|e| CodecError::Malformed(e.to_string()))?;
    if !rest.is_empty() {
        return Err(CodecError::Malformed(format!(
            "{} trailing bytes",
            rest.len()
        )));
    }
    Ok(msg)
}

/// The schema version a postcard message starts with (its first field).
pub(crate) fn schema_version(bytes: &[u8]) -> Result<u16, CodecError> {
    postcard::take_from_bytes::<u16>(bytes)
        .map(|(version, _)| version)
        .map_err(|e| CodecError::Malformed(format!("no schema version: {e}")))
}

/// The JSON view of any message (the policy, the stats).
pub fn to_json<T: Serialize>(msg: &T) -> Result<Vec<u8>, CodecError> {
    serde_json::to_vec(msg).map_err(|e| CodecError::Malformed(e.to_string()))
}

/// Reads a JSON view back.
pub fn from_json<'a, T: Deserialize<'a>>(bytes: &'a [u8]) -> Result<T, CodecError> {
    serde_json::from_slice(bytes).map_err(|e| CodecError::Malformed(e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{PackedTransitions, RunAck, Source};
    use agents::model::{Displacement, Transition};
    use proptest::prelude::*;
    use std::borrow::Cow;

    fn batch(ts: &[Transition], worker: &str, seq: u64) -> TransitionBatch<'static> {
        TransitionBatch {
            schema_version: SCHEMA_VERSION,
            fleet: Cow::Borrowed("f"),
            env_hash: 0xdead_beef,
            source: Source::Sim,
            worker_id: Cow::Owned(worker.to_owned()),
            run_id: 7,
            seq,
            low_water: 0,
            policy_version: 3,
            transitions: PackedTransitions::from_transitions(ts),
        }
    }

    fn policy(n: usize, version: u64) -> Policy {
        Policy {
            schema_version: SCHEMA_VERSION,
            fleet: "f".into(),
            env_hash: 1,
            version,
            agent: "sc_rmax".into(),
            actions: (0..n).map(|i| (i % 4) as u16).collect(),
            values: (0..n).map(|i| i as f64 * 0.5).collect(),
            knownness: vec![0.25; n],
            types: vec![1; n],
            n_types: 2,
            sim_transitions: 10,
            real_transitions: 2,
            issued_at_unix_ms: 1_765_000_000_000,
        }
    }

    fn transition() -> impl Strategy<Value = Transition> {
        let displacement = proptest::option::of(
            (
                -10f32..10.0,
                -10f32..10.0,
                -3.1f32..3.1,
                any::<bool>(),
                any::<bool>(),
            )
                .prop_map(
                    |(forward_m, lateral_m, turn_rad, wall_contact, off_cell)| Displacement {
                        forward_m,
                        lateral_m,
                        turn_rad,
                        wall_contact,
                        off_cell,
                    },
                ),
        );
        (
            any::<u32>(),
            any::<u16>(),
            any::<u16>(),
            -1e6f32..1e6,
            displacement,
        )
            .prop_map(
                |(state, action, outcome, reward, displacement)| Transition {
                    state,
                    action,
                    outcome,
                    reward,
                    displacement,
                },
            )
    }

    #[test]
    fn wrong_schema_is_told_apart_from_garbage() {
        let mut b = batch(&[], "w", 0);
        // Batches of the schemas before the displacement, the off-cell flag and the
        // acknowledgement's learner epoch.
        for old in [1, 2, 3] {
            b.schema_version = old;
            let bytes = encode(&b).unwrap();
            assert_eq!(
                decode::<TransitionBatch>(&bytes),
                Err(CodecError::WrongSchema {
                    got: old,
                    expected: SCHEMA_VERSION
                })
            );
        }
        assert!(matches!(
            decode::<TransitionBatch>(&[]),
            Err(CodecError::Malformed(_))
        ));
    }

    #[test]
    fn truncated_and_padded_batches_are_malformed() {
        let bytes = encode(&batch(
            &[Transition {
                state: 1,
                action: 1,
                outcome: 1,
                reward: 0.0,
                displacement: None,
            }],
            "w",
            0,
        ))
        .unwrap();
        for cut in 0..bytes.len() {
            assert!(
                decode::<TransitionBatch>(&bytes[..cut]).is_err(),
                "cut {cut}"
            );
        }
        let mut padded = bytes.clone();
        padded.push(0);
        assert!(matches!(
            decode::<TransitionBatch>(&padded),
            Err(CodecError::Malformed(_))
        ));
    }

    #[test]
    fn ack_and_policy_json_round_trip() {
        let ack = Ack {
            schema_version: SCHEMA_VERSION,
            fleet: "f".into(),
            worker_id: "w".into(),
            learner_id: "learner".into(),
            epoch: 1 << 20,
            durable: true,
            runs: vec![RunAck {
                run_id: 9,
                highest_contiguous_seq: 41,
                transitions: 4200,
            }],
        };
        assert_eq!(decode::<Ack>(&encode(&ack).unwrap()).unwrap(), ack);
        let p = policy(16, 5);
        assert_eq!(from_json::<Policy>(&to_json(&p).unwrap()).unwrap(), p);
    }

    proptest! {
        #[test]
        fn batches_round_trip(ts in proptest::collection::vec(transition(), 0..200),
                              worker in "[a-z0-9]{1,12}", seq in any::<u64>()) {
            let b = batch(&ts, &worker, seq);
            let bytes = encode(&b).unwrap();
            let back: TransitionBatch = decode(&bytes).unwrap();
            prop_assert_eq!(back.transitions.iter().collect::<Vec<_>>(), ts);
            prop_assert_eq!(back, b);
        }

        #[test]
        fn policies_round_trip(n in 0usize..300, version in any::<u64>()) {
            let p = policy(n, version);
            prop_assert_eq!(decode::<Policy>(&encode(&p).unwrap()).unwrap(), p);
        }

        #[test]
        fn garbage_never_panics(bytes in proptest::collection::vec(any::<u8>(), 0..512)) {
            let _ = decode::<TransitionBatch>(&bytes);
            let _ = decode::<Policy>(&bytes);
            let _ = decode::<Ack>(&bytes);
            let _ = from_json::<Policy>(&bytes);
        }

        #[test]
        fn flipped_bytes_never_panic(ts in proptest::collection::vec(transition(), 1..50),
                                     at in any::<prop::sample::Index>(), bit in 0u8..8) {
            let mut bytes = encode(&batch(&ts, "w", 1)).unwrap();
            let i = at.index(bytes.len());
            bytes[i] ^= 1 << bit;
            let _ = decode::<TransitionBatch>(&bytes);
        }
    }
}
