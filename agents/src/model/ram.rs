//! The relocation action model (RAM) of Leffler et al. (2007), as used by the paper:
//! finite states `S`, actions `A`, outcomes `O = {0..H}`, a next-state function
//! `eta(s, o) -> s'` and its inverse `zeta(s, s') -> o`, both precomputed as tables.
//!
//! With types `beta: S -> K` and outcome models `T_k: A -> D(O)` the transition law is
//!
//! ```text
//! P(s' | s, a) = sum_{o : eta(s, o) = s'} sum_k beta_sk T_k(a)[o]
//! ```
//!
//! `eta` is many-to-one at walls (every blocked move clamps to `s`), so `zeta` returns the
//! lowest outcome that reaches `s'` (its canonical preimage). Learners are fed the outcome
//! the environment observed, never `zeta` of a clamped move.

use crate::hash::Fnv1a;
use crate::model::RamError;
use serde::{Deserialize, Serialize};

/// Index of a state.
pub type StateId = u32;
/// Index of an action (a motion primitive).
pub type ActionId = u16;
/// Index of an outcome (a relocation).
pub type OutcomeId = u16;

/// `Some(i)` when `i < n`.
fn in_range(i: usize, n: usize) -> Option<usize> {
    (i < n).then_some(i)
}

/// The sizes of a relocation action model: `|S|`, `|A|`, `H = |O|`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct RamSpec {
    /// Number of states `|S|`.
    pub n_states: usize,
    /// Number of actions `|A|`.
    pub n_actions: usize,
    /// Number of outcomes `H`.
    pub n_outcomes: usize,
}

impl RamSpec {
    /// The sizes `|S|`, `|A|` and `H`, in that order.
    pub const fn new(n_states: usize, n_actions: usize, n_outcomes: usize) -> Self {
        RamSpec {
            n_states,
            n_actions,
            n_outcomes,
        }
    }

    /// Checks a state index.
    pub fn check_state(&self, s: StateId) -> Result<usize, RamError> {
        in_range(s as usize, self.n_states).ok_or(RamError::StateOutOfRange {
            state: s,
            n_states: self.n_states,
        })
    }

    /// Checks an action index.
    pub fn check_action(&self, a: ActionId) -> Result<usize, RamError> {
        in_range(a as usize, self.n_actions).ok_or(RamError::ActionOutOfRange {
            action: a,
            n_actions: self.n_actions,
        })
    }

    /// Checks an outcome index.
    pub fn check_outcome(&self, o: OutcomeId) -> Result<usize, RamError> {
        in_range(o as usize, self.n_outcomes).ok_or(RamError::OutcomeOutOfRange {
            outcome: o,
            n_outcomes: self.n_outcomes,
        })
    }

    /// Flat index of `(s, a)` in an `S x A` table.
    #[inline]
    pub fn sa(&self, s: usize, a: usize) -> usize {
        s * self.n_actions + a
    }

    /// Flat index of `(s, a, o)` in an `S x A x H` table.
    #[inline]
    pub fn sao(&self, s: usize, a: usize, o: usize) -> usize {
        (s * self.n_actions + a) * self.n_outcomes + o
    }

    /// `S x A x H` as text, for error messages.
    pub fn shape(&self) -> String {
        format!("{}x{}x{}", self.n_states, self.n_actions, self.n_outcomes)
    }

    /// Returns an error unless `other` has the same sizes.
    pub fn check_same(&self, other: &RamSpec) -> Result<(), RamError> {
        if self == other {
            Ok(())
        } else {
            Err(RamError::ShapeMismatch {
                expected: self.shape(),
                got: other.shape(),
            })
        }
    }
}

/// The relocation structure: `eta` as an `S x H` table and `zeta` as, for each state, the
/// sorted list of `(s', o)` pairs with `o` the canonical preimage of `s'`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Ram {
    spec: RamSpec,
    eta: Vec<StateId>,
    zeta: Vec<Vec<(StateId, OutcomeId)>>,
}

impl Ram {
    /// Builds the tables from `eta(s, o)`, given as a row-major `S x H` vector.
    pub fn new(spec: RamSpec, eta: Vec<StateId>) -> Result<Self, RamError> {
        if spec.n_states == 0 || spec.n_actions == 0 || spec.n_outcomes == 0 {
            return Err(RamError::InvalidModel(format!(
                "empty model {}",
                spec.shape()
            )));
        }
        if eta.len() != spec.n_states * spec.n_outcomes {
            return Err(RamError::ShapeMismatch {
                expected: format!("{} eta entries", spec.n_states * spec.n_outcomes),
                got: format!("{}", eta.len()),
            });
        }
        if let Some(&bad) = eta.iter().find(|&&t| t as usize >= spec.n_states) {
            return Err(RamError::InvalidModel(format!("eta points to state {bad}")));
        }
        let zeta = (0..spec.n_states)
            .map(|s| {
                let mut row: Vec<(StateId, OutcomeId)> = Vec::new();
                for o in 0..spec.n_outcomes {
                    let t = eta[s * spec.n_outcomes + o];
                    if !row.iter().any(|&(u, _)| u == t) {
                        row.push((t, o as OutcomeId));
                    }
                }
                row.sort_unstable();
                row
            })
            .collect();
        Ok(Ram { spec, eta, zeta })
    }

    /// The sizes.
    pub fn spec(&self) -> &RamSpec {
        &self.spec
    }

    /// `eta(s, o)`: the state that outcome `o` relocates `s` to.
    pub fn eta(&self, s: StateId, o: OutcomeId) -> Result<StateId, RamError> {
        let s = self.spec.check_state(s)?;
        let o = self.spec.check_outcome(o)?;
        Ok(self.eta[s * self.spec.n_outcomes + o])
    }

    /// `eta` without checks, for inner loops over valid indices.
    #[inline]
    pub fn eta_unchecked(&self, s: usize, o: usize) -> usize {
        self.eta[s * self.spec.n_outcomes + o] as usize
    }

    /// `zeta(s, s')`: the canonical outcome taking `s` to `s'`, or `None` when no outcome does.
    pub fn zeta(&self, s: StateId, next: StateId) -> Result<Option<OutcomeId>, RamError> {
        let i = self.spec.check_state(s)?;
        self.spec.check_state(next)?;
        let row = &self.zeta[i];
        Ok(row
            .binary_search_by_key(&next, |&(t, _)| t)
            .ok()
            .map(|k| row[k].1))
    }

    /// A stable 64-bit fingerprint of the tables (FNV-1a), used in environment-spec hashes.
    pub fn fingerprint(&self) -> u64 {
        let mut h = Fnv1a::default();
        for n in [
            self.spec.n_states,
            self.spec.n_actions,
            self.spec.n_outcomes,
        ] {
            h.write(&(n as u64).to_le_bytes());
        }
        for &t in &self.eta {
            h.write(&t.to_le_bytes());
        }
        h.finish()
    }
}
