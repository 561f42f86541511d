//! The transition batch: what a sim worker or the robot bridge sends to the learner.
//!
//! Transitions travel packed, [`TRANSITION_BYTES`] bytes each, little-endian
//! `state u32 | action u16 | outcome u16 | reward f32`, inside one postcard byte string.
//! Decoding borrows the payload (no copy, no allocation per transition) and the learner
//! folds the records straight into its counts.

use crate::keys::Source;
use agents::model::{RamSpec, Transition};
use serde::de::{self, Deserializer, Visitor};
use serde::{Deserialize, Serialize, Serializer};
use std::borrow::Cow;
use std::fmt;

/// Bytes per packed transition.
pub const TRANSITION_BYTES: usize = 12;

/// A batch of transitions from one worker run, numbered for de-duplication and acks.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TransitionBatch<'a> {
    /// The wire schema version ([`crate::SCHEMA_VERSION`]); always the first field.
    pub schema_version: u16,
    /// The fleet the sender belongs to.
    #[serde(borrow)]
    pub fleet: Cow<'a, str>,
    /// The environment-spec hash (`agents::model::EnvSpec::fingerprint`) the transitions were
    /// drawn from.
    pub env_hash: u64,
    /// Sim or real.
    pub source: Source,
    /// The sender's worker id (also the last key segment).
    #[serde(borrow)]
    pub worker_id: Cow<'a, str>,
    /// A random id drawn at each process start: sequence numbers restart with it.
    pub run_id: u64,
    /// The batch's sequence number within the run, from 0.
    pub seq: u64,
    /// Every sequence number below this one the sender no longer holds (acknowledged or
    /// dropped from its bounded resend buffer): the learner need not wait for them.
    pub low_water: u64,
    /// The policy version that chose the actions (0: the exploratory rule before any policy).
    pub policy_version: u64,
    /// The transitions, packed.
    #[serde(borrow)]
    pub transitions: PackedTransitions<'a>,
}

/// What every batch of one sender's run carries unchanged: its fleet, environment-spec hash,
/// source, worker id and run id. [`BatchStamp::batch`] adds the numbering of one batch, so no
/// sender builds a [`TransitionBatch`] by hand.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BatchStamp {
    /// The sender's fleet.
    pub fleet: String,
    /// The environment-spec hash of its transitions.
    pub env_hash: u64,
    /// Sim or real.
    pub source: Source,
    /// The sender's worker id (the last segment of its key).
    pub worker_id: String,
    /// The sender's run id ([`crate::new_run_id`]).
    pub run_id: u64,
}

impl BatchStamp {
    /// Batch `seq` of this run, of the current schema, holding `transitions` chosen by
    /// `policy_version`, with everything below `low_water` no longer held by the sender.
    pub fn batch<'a>(
        &'a self,
        seq: u64,
        low_water: u64,
        policy_version: u64,
        transitions: PackedTransitions<'a>,
    ) -> TransitionBatch<'a> {
        TransitionBatch {
            schema_version: crate::SCHEMA_VERSION,
            fleet: Cow::Borrowed(&self.fleet),
            env_hash: self.env_hash,
            source: self.source,
            worker_id: Cow::Borrowed(&self.worker_id),
            run_id: self.run_id,
            seq,
            low_water,
            policy_version,
            transitions,
        }
    }
}

impl TransitionBatch<'_> {
    /// This batch with every borrowed field copied, to keep it past what it borrows from.
    pub fn into_owned(self) -> TransitionBatch<'static> {
        TransitionBatch {
            fleet: Cow::Owned(self.fleet.into_owned()),
            worker_id: Cow::Owned(self.worker_id.into_owned()),
            transitions: self.transitions.into_owned(),
            ..self
        }
    }
}

/// Transitions packed [`TRANSITION_BYTES`] bytes each; borrowed when decoded.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct PackedTransitions<'a>(Cow<'a, [u8]>);

impl<'a> PackedTransitions<'a> {
    /// These transitions, copied if borrowed.
    pub fn into_owned(self) -> PackedTransitions<'static> {
        PackedTransitions(Cow::Owned(self.0.into_owned()))
    }

    /// An empty, owned buffer with room for `n` transitions.
    pub fn with_capacity(n: usize) -> PackedTransitions<'static> {
        PackedTransitions(Cow::Owned(Vec::with_capacity(n * TRANSITION_BYTES)))
    }

    /// Packs a slice of transitions.
    pub fn from_transitions(ts: &[Transition]) -> PackedTransitions<'static> {
        let mut p = PackedTransitions::with_capacity(ts.len());
        for t in ts {
            p.push(t);
        }
        p
    }

    /// A borrowed view of the same records (to encode without moving the buffer).
    pub fn view(&self) -> PackedTransitions<'_> {
        PackedTransitions(Cow::Borrowed(&self.0))
    }

    /// Appends one transition.
    pub fn push(&mut self, t: &Transition) {
        let buf = self.0.to_mut();
        buf.extend_from_slice(&t.state.to_le_bytes());
        buf.extend_from_slice(&t.action.to_le_bytes());
        buf.extend_from_slice(&t.outcome.to_le_bytes());
        buf.extend_from_slice(&t.reward.to_le_bytes());
    }

    /// How many transitions it holds.
    pub fn len(&self) -> usize {
        self.0.len() / TRANSITION_BYTES
    }

    /// Whether it holds none.
    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    /// Empties the buffer, keeping its allocation.
    pub fn clear(&mut self) {
        self.0.to_mut().clear();
    }

    /// The transitions, unpacked on the fly.
    pub fn iter(&self) -> impl ExactSizeIterator<Item = Transition> + '_ {
        self.0.chunks_exact(TRANSITION_BYTES).map(unpack)
    }

    /// Whether every transition passes [`Transition::validate`] against `spec` (indices in
    /// range, finite reward). One branch-free pass over the records, so that the learner can
    /// check a whole batch before it folds any of it at a fraction of the fold's cost.
    pub fn all_valid(&self, spec: &RamSpec) -> bool {
        let (s, a, o) = (spec.n_states, spec.n_actions, spec.n_outcomes);
        self.0
            .chunks_exact(TRANSITION_BYTES)
            .map(unpack)
            .fold(true, |ok, t| {
                ok & ((t.state as usize) < s)
                    & ((t.action as usize) < a)
                    & ((t.outcome as usize) < o)
                    & t.reward.is_finite()
            })
    }
}

/// One record back into a transition.
#[inline(always)]
fn unpack(r: &[u8]) -> Transition {
    Transition {
        state: u32::from_le_bytes([r[0], r[1], r[2], r[3]]),
        action: u16::from_le_bytes([r[4], r[5]]),
        outcome: u16::from_le_bytes([r[6], r[7]]),
        reward: f32::from_le_bytes([r[8], r[9], r[10], r[11]]),
    }
}

impl Serialize for PackedTransitions<'_> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_bytes(&self.0)
    }
}

impl<'de: 'a, 'a> Deserialize<'de> for PackedTransitions<'a> {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        d.deserialize_bytes(PackedVisitor)
    }
}

/// Accepts a byte string whose length is a whole number of records.
struct PackedVisitor;

impl PackedVisitor {
    fn check<E: de::Error>(len: usize) -> Result<(), E> {
        if len.is_multiple_of(TRANSITION_BYTES) {
            Ok(())
        } else {
            Err(E::custom(format!(
                "packed transitions of {len} bytes: not a multiple of {TRANSITION_BYTES}"
            )))
        }
    }
}

impl<'de> Visitor<'de> for PackedVisitor {
    type Value = PackedTransitions<'de>;

    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "a byte string of {TRANSITION_BYTES}-byte transitions")
    }

    fn visit_borrowed_bytes<E: de::Error>(self, v: &'de [u8]) -> Result<Self::Value, E> {
        Self::check(v.len())?;
        Ok(PackedTransitions(Cow::Borrowed(v)))
    }

    fn visit_bytes<E: de::Error>(self, v: &[u8]) -> Result<Self::Value, E> {
        Self::check(v.len())?;
        Ok(PackedTransitions(Cow::Owned(v.to_vec())))
    }

    fn visit_byte_buf<E: de::Error>(self, v: Vec<u8>) -> Result<Self::Value, E> {
        Self::check(v.len())?;
        Ok(PackedTransitions(Cow::Owned(v)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn packing_round_trips() {
        let ts = [
            Transition {
                state: 70_000,
                action: 3,
                outcome: 4,
                reward: -0.5,
            },
            Transition {
                state: 0,
                action: u16::MAX,
                outcome: 0,
                reward: 1.0,
            },
        ];
        let p = PackedTransitions::from_transitions(&ts);
        assert_eq!(p.len(), 2);
        assert_eq!(p.iter().collect::<Vec<_>>(), ts);
    }

    #[test]
    fn all_valid_agrees_with_validate() {
        let spec = RamSpec {
            n_states: 70_001,
            n_actions: 4,
            n_outcomes: 5,
        };
        let good = Transition {
            state: 70_000,
            action: 3,
            outcome: 4,
            reward: -0.5,
        };
        let bad = [
            Transition {
                state: 70_001,
                ..good
            },
            Transition { action: 4, ..good },
            Transition { outcome: 5, ..good },
            Transition {
                reward: f32::NAN,
                ..good
            },
            Transition {
                reward: f32::INFINITY,
                ..good
            },
        ];
        assert!(PackedTransitions::from_transitions(&[good; 9]).all_valid(&spec));
        assert!(PackedTransitions::default().all_valid(&spec));
        for b in bad {
            assert!(b.validate(&spec).is_err());
            for at in [0, 4, 8] {
                let mut ts = [good; 9];
                ts[at] = b;
                assert!(
                    !PackedTransitions::from_transitions(&ts).all_valid(&spec),
                    "{b:?} at {at}"
                );
            }
        }
    }
}
