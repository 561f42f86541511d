//! The transition batch: what a sim worker or the robot bridge sends to the learner.
//!
//! Transitions travel packed, [`TRANSITION_BYTES`] bytes each, little-endian
//!
//! ```text
//! state u32 | action u16 | outcome u16 | reward f32 | flags u8 | forward f32 | lateral f32 | turn f32
//! ```
//!
//! inside one postcard byte string. `flags` bit 0 says the record carries the body's
//! continuous [`agents::model::Displacement`] (the three floats, m and rad); bit 1 that the
//! body touched the wall during it; bit 2 (schema 3) that it was off its start cell
//! (`agents::envs::snake::OnCellRule`). Every other bit is zero, and so are the floats and
//! bits 1 and 2 of a record without a displacement (the grid's). Decoding borrows the payload (no copy, no
//! allocation per transition) and the learner folds the records straight into its counts.
use crate::keys::Source;
use agents::model::{Displacement, RamSpec, Transition};
use serde::de::{self, Deserializer, Visitor};
use serde::{Deserialize, Serialize, Serializer};
use std::borrow::Cow;
use std::fmt;

/// Bytes per packed transition (schemas 2 and 3; schema 1 had 12, without the displacement).
pub const TRANSITION_BYTES: usize = 25;

/// `flags` bit: the record carries a displacement.
const HAS_DISPLACEMENT: u8 = 1;
/// `flags` bit: the body touched the wall during the primitive.
const WALL_CONTACT: u8 = 2;
/// `flags` bit: less of the body than the on-cell rule asks lay over the start cell.
const OFF_CELL: u8 = 4;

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
        let (flags, d) = match t.displacement {
            Some(d) => (
                HAS_DISPLACEMENT
                    | if d.wall_contact { WALL_CONTACT } else { 0 }
                    | if d.off_cell { OFF_CELL } else { 0 },
                d.components(),
            ),
            None => (0, [0.0; 3]),
        };
        buf.push(flags);
        for x in d {
            buf.extend_from_slice(&x.to_le_bytes());
        }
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
    /// range, finite reward, a finite and bounded displacement) and has well-formed flags (no
    /// unknown bit; no wall bit or nonzero float without a displacement). One branch-free pass
    /// over the records, so that the learner can check a whole batch before it folds any of
    /// it at a fraction of the fold's cost.
    pub fn all_valid(&self, spec: &RamSpec) -> bool {
        let (s, a, o) = (spec.n_states, spec.n_actions, spec.n_outcomes);
        let (max_m, max_turn) = (Displacement::MAX_M, std::f32::consts::PI);
        self.0.chunks_exact(TRANSITION_BYTES).fold(true, |ok, r| {
            let state = u32::from_le_bytes([r[0], r[1], r[2], r[3]]);
            let action = u16::from_le_bytes([r[4], r[5]]);
            let outcome = u16::from_le_bytes([r[6], r[7]]);
            let reward = f32::from_le_bytes([r[8], r[9], r[10], r[11]]);
            let flags = r[12];
            let [forward, lateral, turn] = floats(r);
            let has = flags & HAS_DISPLACEMENT != 0;
            // `abs() <= bound` is false for NaN; a record without a displacement has zero bytes.
            let bounded =
                (forward.abs() <= max_m) & (lateral.abs() <= max_m) & (turn.abs() <= max_turn);
            let blank = r[12..].iter().fold(0u8, |acc, &b| acc | b) == 0;
            ok & ((state as usize) < s)
                & ((action as usize) < a)
                & ((outcome as usize) < o)
                & reward.is_finite()
                & (flags & !(HAS_DISPLACEMENT | WALL_CONTACT | OFF_CELL) == 0)
                & ((has & bounded) | blank)
        })
    }
}

/// The three displacement floats of a record.
#[inline(always)]
fn floats(r: &[u8]) -> [f32; 3] {
    let f = |i: usize| f32::from_le_bytes([r[i], r[i + 1], r[i + 2], r[i + 3]]);
    [f(13), f(17), f(21)]
}

/// One record back into a transition (flags beyond the three defined are not looked at here:
/// [`PackedTransitions::all_valid`] refuses them).
#[inline(always)]
fn unpack(r: &[u8]) -> Transition {
    let flags = r[12];
    let [forward_m, lateral_m, turn_rad] = floats(r);
    Transition {
        state: u32::from_le_bytes([r[0], r[1], r[2], r[3]]),
        action: u16::from_le_bytes([r[4], r[5]]),
        outcome: u16::from_le_bytes([r[6], r[7]]),
        reward: f32::from_le_bytes([r[8], r[9], r[10], r[11]]),
        displacement: (flags & HAS_DISPLACEMENT != 0).then_some(Displacement {
            forward_m,
            lateral_m,
            turn_rad,
            wall_contact: flags & WALL_CONTACT != 0,
            off_cell: flags & OFF_CELL != 0,
        }),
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
                displacement: None,
            },
            Transition {
                state: 0,
                action: u16::MAX,
                outcome: 0,
                reward: 1.0,
                displacement: None,
            },
        ];
        let p = PackedTransitions::from_transitions(&ts);
        assert_eq!(p.len(), 2);
        assert_eq!(p.0.len(), 2 * TRANSITION_BYTES);
        assert_eq!(p.iter().collect::<Vec<_>>(), ts);
    }

    #[test]
    fn all_valid_agrees_with_validate() {
        let spec = RamSpec::new(70_001, 4, 5);
        let good = Transition {
            state: 70_000,
            action: 3,
            outcome: 4,
            reward: -0.5,
            displacement: None,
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
        let measured = Transition {
            displacement: Some(Displacement {
                forward_m: 0.2,
                lateral_m: -0.05,
                turn_rad: 0.3,
                wall_contact: true,
                off_cell: true,
            }),
            ..good
        };
        let moved = |forward_m| Transition {
            displacement: Some(Displacement {
                forward_m,
                ..Displacement::default()
            }),
            ..good
        };
        let bad = bad.into_iter().chain([
            moved(f32::NAN),
            moved(10.01),
            moved(f32::NEG_INFINITY),
            Transition {
                displacement: Some(Displacement {
                    turn_rad: -3.15,
                    ..Displacement::default()
                }),
                ..good
            },
        ]);
        assert!(
            PackedTransitions::from_transitions(&[good, measured, moved(-9.9)]).all_valid(&spec)
        );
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

    #[test]
    fn records_with_bad_flags_are_refused() {
        let spec = RamSpec::new(4, 4, 5);
        let t = Transition::discrete(1, 2, 3, 0.5);
        let record = PackedTransitions::from_transitions(&[t]).0.into_owned();
        assert!(PackedTransitions(Cow::Owned(record.clone())).all_valid(&spec));
        let with = |edit: fn(&mut Vec<u8>)| {
            let mut r = record.clone();
            edit(&mut r);
            PackedTransitions(Cow::Owned(r)).all_valid(&spec)
        };
        // An unknown flag bit; a wall or off-cell bit without a displacement; floats without one.
        assert!(!with(|r| r[12] = 8));
        assert!(!with(|r| r[12] = WALL_CONTACT));
        assert!(!with(|r| r[12] = OFF_CELL));
        assert!(!with(|r| r[13..17].copy_from_slice(&0.1f32.to_le_bytes())));
        // With the displacement bit the same floats are a displacement.
        assert!(with(|r| {
            r[12] = HAS_DISPLACEMENT | WALL_CONTACT | OFF_CELL;
            r[13..17].copy_from_slice(&0.1f32.to_le_bytes());
        }));
    }
}
