//! One observed step `(s, a, o, r)`: the paper's data point `d = (s, a, s') = (s, a, zeta(s, s'))`,
//! with the outcome recorded directly by the environment.

use crate::model::RamError;
use crate::model::{ActionId, OutcomeId, RamSpec, StateId};
use serde::{Deserialize, Serialize};

/// One observed relocation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Transition {
    /// The state acted in.
    pub state: StateId,
    /// The motion primitive taken.
    pub action: ActionId,
    /// The relocation observed.
    pub outcome: OutcomeId,
    /// The reward received.
    pub reward: f32,
}

impl Transition {
    /// Checks every index against `spec` and that the reward is finite.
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
        Ok(())
    }
}
