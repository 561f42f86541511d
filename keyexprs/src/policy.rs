//! The policy the learner publishes: one greedy action per state plus what the model knows.
//! Its JSON form (the same field names) is what clients in other languages read.

use serde::{Deserialize, Serialize};

/// One published policy version.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Policy {
    /// The wire schema version ([`crate::SCHEMA_VERSION`]); always the first field.
    pub schema_version: u16,
    /// The fleet it belongs to.
    pub fleet: String,
    /// The environment-spec hash of the model.
    pub env_hash: u64,
    /// Increases by one with every publication, across learner restarts.
    pub version: u64,
    /// The learner that computed it (`sc_rmax`, `rmax`, `ram_rmax_oracle`).
    pub agent: String,
    /// The greedy action of every state.
    pub actions: Vec<u16>,
    /// The optimistic state values `V(s)`.
    pub values: Vec<f64>,
    /// Per-state known-ness in `[0, 1]`.
    pub knownness: Vec<f32>,
    /// The most likely type (terrain cluster) of every state.
    pub types: Vec<u32>,
    /// How many types the model uses.
    pub n_types: u32,
    /// Sim transitions the model rests on.
    pub sim_transitions: u64,
    /// Real transitions the model rests on.
    pub real_transitions: u64,
}

impl Policy {
    /// Number of states it covers.
    pub fn n_states(&self) -> usize {
        self.actions.len()
    }

    /// The mean known-ness over states.
    pub fn known_fraction(&self) -> f64 {
        if self.knownness.is_empty() {
            return 0.0;
        }
        self.knownness.iter().map(|&k| k as f64).sum::<f64>() / self.knownness.len() as f64
    }

    /// Whether the per-state vectors agree in length with `n_states` and every value is finite.
    pub fn is_consistent(&self, n_states: usize) -> bool {
        self.actions.len() == n_states
            && self.values.len() == n_states
            && self.knownness.len() == n_states
            && self.types.len() == n_states
            && self.values.iter().all(|v| v.is_finite())
            && self.knownness.iter().all(|k| k.is_finite())
    }
}
