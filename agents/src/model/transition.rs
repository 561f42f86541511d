//! One observed step `(s, a, o, r)`: the paper's data point `d = (s, a, s') = (s, a, zeta(s, s'))`,
//! with the outcome recorded directly by the environment.

use crate::model::{ActionId, OutcomeId, RamSpec, StateId};
use crate::model::{Displacement, RamError};
use serde::{Deserialize, Serialize};

/// One observed relocation. The default is state 0, action 0, outcome 0, reward 0 and no
/// displacement: a valid grid transition, for tests and benchmarks that need any one.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Transition {
    /// The state acted in.
    pub state: StateId,
    /// The motion primitive taken.
    pub action: ActionId,
    /// The relocation observed.
    pub outcome: OutcomeId,
    /// The reward received.
    pub reward: f32,
    /// The body's continuous displacement over the primitive, where the environment measures
    /// one (the snake, sim or real); `None` on the grid.
    pub displacement: Option<Displacement>,
}

impl Transition {
    /// A transition without a measured displacement (the grid's kind).
    pub fn discrete(state: StateId, action: ActionId, outcome: OutcomeId, reward: f32) -> Self {
        Transition {
            state,
            action,
            outcome,
            reward,
            displacement: None,
        }
    }

    /// Checks every index against `spec`, that the reward is finite and that a displacement
    /// passes [`Displacement::validate`].
    pub fn validate(&self, spec: &RamSpec) -> Result<(), RamError> {
        spec.check_state(self.state)?;
        spec.check_action(self.action)?;
        spec.check_outcome(self.outcome)?;
        if !self.reward.is_finite() {
            return Err(RamError::NotFinite {
                what: "reward",
                value: self.reward as f64,
            });
        }
        match &self.displacement {
            Some(d) => d.validate(),
            None => Ok(()),
        }
    }
}
