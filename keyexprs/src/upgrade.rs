//! Payloads of an earlier schema that a sender still holds on disk: the robot bridge's journal
//! keeps unacknowledged batches across a software upgrade, and they must reach a learner of
//! the current schema rather than be refused or lost.
//!
//! Schema 3 differs from schema 2 only in a flag bit that schema 2 left zero (off-cell), and
//! schema 4 from schema 3 only in the acknowledgement, so a batch of schema 2 or 3 upgrades
//! by its version alone. Schema 1 differs from schema 2 in the packed
//! record: 12 bytes,
//! `state u32 | action u16 | outcome u16 | reward f32`, with no displacement. Upgrading keeps
//! every header field (fleet, env hash, source, worker, run id, sequence numbers, policy
//! version) and every transition, with `displacement: None`.

use crate::codec::{encode, schema_version, CodecError, SCHEMA_VERSION};
use crate::keys::Source;
use crate::{PackedTransitions, TransitionBatch};
use agents::model::Transition;
use serde::{Deserialize, Serialize};
use std::borrow::Cow;

/// Bytes per packed transition in schema 1.
pub const TRANSITION_BYTES_V1: usize = 12;

/// A [`TransitionBatch`] of schema 1, field for field (postcard encodes a byte string and a
/// byte sequence alike, so its records read as bytes).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TransitionBatchV1<'a> {
    /// 1.
    pub schema_version: u16,
    /// The sender's fleet.
    #[serde(borrow)]
    pub fleet: Cow<'a, str>,
    /// The environment-spec hash.
    pub env_hash: u64,
    /// Sim or real.
    pub source: Source,
    /// The sender's worker id.
    #[serde(borrow)]
    pub worker_id: Cow<'a, str>,
    /// The sender's run id.
    pub run_id: u64,
    /// The batch's sequence number.
    pub seq: u64,
    /// Every sequence number below this one the sender no longer holds.
    pub low_water: u64,
    /// The policy version that chose the actions.
    pub policy_version: u64,
    /// [`TRANSITION_BYTES_V1`]-byte records.
    pub transitions: Vec<u8>,
}

/// `bytes` as a batch of the current schema: borrowed unchanged if it is of the current
/// schema (not decoded here: the caller decodes it), converted if it is of schema 1 or 2,
/// and an error otherwise (another version, or a schema-1 payload that is not a batch).
pub fn upgrade_batch(bytes: &[u8]) -> Result<Cow<'_, [u8]>, CodecError> {
    match schema_version(bytes)? {
        SCHEMA_VERSION => return Ok(Cow::Borrowed(bytes)),
        // Versions 2 to 4 are all the one-byte varint that starts the payload.
        2 | 3 => {
            let mut up = bytes.to_vec();
            up[0] = SCHEMA_VERSION as u8;
            return Ok(Cow::Owned(up));
        }
        1 => {}
        got => {
            return Err(CodecError::WrongSchema {
                got,
                expected: SCHEMA_VERSION,
            })
        }
    }
    let (old, rest) = postcard::take_from_bytes::<TransitionBatchV1>(bytes)
        .map_err(|e| CodecError::Malformed(format!("schema-1 batch: {e}")))?;
    if !rest.is_empty() {
        return Err(CodecError::Malformed(format!(
            "schema-1 batch: {} trailing bytes",
            rest.len()
        )));
    }
    if !old.transitions.len().is_multiple_of(TRANSITION_BYTES_V1) {
        return Err(CodecError::Malformed(format!(
            "schema-1 batch: {} bytes of records, not a multiple of {TRANSITION_BYTES_V1}",
            old.transitions.len()
        )));
    }
    let mut packed = PackedTransitions::with_capacity(old.transitions.len() / TRANSITION_BYTES_V1);
    for r in old.transitions.chunks_exact(TRANSITION_BYTES_V1) {
        packed.push(&Transition::discrete(
            u32::from_le_bytes([r[0], r[1], r[2], r[3]]),
            u16::from_le_bytes([r[4], r[5]]),
            u16::from_le_bytes([r[6], r[7]]),
            f32::from_le_bytes([r[8], r[9], r[10], r[11]]),
        ));
    }
    encode(&TransitionBatch {
        schema_version: SCHEMA_VERSION,
        fleet: old.fleet,
        env_hash: old.env_hash,
        source: old.source,
        worker_id: old.worker_id,
        run_id: old.run_id,
        seq: old.seq,
        low_water: old.low_water,
        policy_version: old.policy_version,
        transitions: packed,
    })
    .map(Cow::Owned)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::decode;

    fn old_batch(records: Vec<u8>) -> TransitionBatchV1<'static> {
        TransitionBatchV1 {
            schema_version: 1,
            fleet: "f".into(),
            env_hash: 9,
            source: Source::Real,
            worker_id: "pi".into(),
            run_id: 7,
            seq: 3,
            low_water: 2,
            policy_version: 5,
            transitions: records,
        }
    }

    #[test]
    fn a_schema_1_batch_upgrades_with_every_field_and_transition() {
        let ts = [
            Transition::discrete(70_000, 3, 4, -0.5),
            Transition::discrete(1, 0, 26, 1.0),
        ];
        let mut records = Vec::new();
        for t in &ts {
            records.extend_from_slice(&t.state.to_le_bytes());
            records.extend_from_slice(&t.action.to_le_bytes());
            records.extend_from_slice(&t.outcome.to_le_bytes());
            records.extend_from_slice(&t.reward.to_le_bytes());
        }
        let v1 = postcard::to_allocvec(&old_batch(records)).unwrap();
        assert!(matches!(
            decode::<TransitionBatch>(&v1),
            Err(CodecError::WrongSchema { got: 1, .. })
        ));
        let up = upgrade_batch(&v1).unwrap();
        let b: TransitionBatch = decode(&up).unwrap();
        assert_eq!(b.transitions.iter().collect::<Vec<_>>(), ts);
        let fields = (b.fleet.as_ref(), b.env_hash, b.source, b.worker_id.as_ref());
        assert_eq!(fields, ("f", 9, Source::Real, "pi"));
        let numbers = (b.run_id, b.seq, b.low_water, b.policy_version);
        assert_eq!(numbers, (7, 3, 2, 5));
        // A current batch passes unchanged.
        assert_eq!(upgrade_batch(&up).unwrap(), Cow::Borrowed(&up[..]));
    }

    #[test]
    fn a_schema_2_batch_upgrades_by_its_version() {
        let moved = Transition {
            displacement: Some(agents::model::Displacement {
                forward_m: 0.2,
                lateral_m: -0.01,
                turn_rad: 0.3,
                wall_contact: true,
                off_cell: false,
            }),
            ..Transition::discrete(5, 1, 2, 0.5)
        };
        let ts = [moved, Transition::discrete(1, 0, 26, 1.0)];
        let stamp = crate::BatchStamp {
            fleet: "f".into(),
            env_hash: 9,
            source: Source::Real,
            worker_id: "pi".into(),
            run_id: 7,
        };
        let batch = stamp.batch(3, 2, 5, PackedTransitions::from_transitions(&ts));
        let mut v2 = encode(&batch).unwrap();
        v2[0] = 2;
        assert!(matches!(
            decode::<TransitionBatch>(&v2),
            Err(CodecError::WrongSchema { got: 2, .. })
        ));
        let up = upgrade_batch(&v2).unwrap();
        let b: TransitionBatch = decode(&up).unwrap();
        assert_eq!(b, batch);
    }

    #[test]
    fn anything_else_is_refused() {
        let torn = postcard::to_allocvec(&old_batch(vec![0; 13])).unwrap();
        assert!(matches!(
            upgrade_batch(&torn),
            Err(CodecError::Malformed(_))
        ));
        let mut future = postcard::to_allocvec(&old_batch(vec![0; 12])).unwrap();
        future[0] = 9;
        assert!(matches!(
            upgrade_batch(&future),
            Err(CodecError::WrongSchema { got: 9, .. })
        ));
        assert!(upgrade_batch(&[1, 2, 3]).is_err());
    }
}
