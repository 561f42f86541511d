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
    /// When the learner issued this copy, in ms since the Unix epoch on its clock: when it
    /// made the policy, or re-issued it unchanged on its permit cadence. A robot acts only
    /// on a policy issued within its `policy_max_age_s` (the dead-man permit).
    pub issued_at_unix_ms: u64,
}

impl Policy {
    /// A policy of `fleet` for the model `env_hash` with `n_states` states that takes
    /// `action` everywhere, knows nothing and rests on no data (agent `constant`): what tests
    /// and tools publish where no learner runs.
    pub fn constant(
        fleet: &str,
        env_hash: u64,
        version: u64,
        n_states: usize,
        action: u16,
    ) -> Policy {
        Policy {
            schema_version: crate::SCHEMA_VERSION,
            fleet: fleet.into(),
            env_hash,
            version,
            agent: "constant".into(),
            actions: vec![action; n_states],
            values: vec![0.0; n_states],
            knownness: vec![0.0; n_states],
            types: vec![0; n_states],
            n_types: 1,
            sim_transitions: 0,
            real_transitions: 0,
            issued_at_unix_ms: crate::unix_ms(),
        }
    }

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

/// What a policy must match before a node acts on it: the node's fleet, its environment-spec
/// hash and the sizes of its model. The sim worker and the robot bridge both admit policies
/// through this, whether they arrive by publication or by the `policy/latest` query.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PolicyGate {
    /// The node's fleet.
    pub fleet: String,
    /// The node's environment-spec hash.
    pub env_hash: u64,
    /// States of the node's model.
    pub n_states: usize,
    /// Actions of the node's model.
    pub n_actions: usize,
}

/// Why a policy was not admitted.
#[derive(Debug, thiserror::Error)]
pub enum PolicyRejection {
    /// The payload is not a policy of this schema.
    #[error("undecodable policy: {0}")]
    Undecodable(#[from] crate::CodecError),
    /// A policy of another fleet, environment or size, or with out-of-range actions or
    /// non-finite values.
    #[error("policy v{version} (fleet {fleet:?}, env hash {env_hash:#x}) does not fit this node")]
    Mismatch {
        /// Its version.
        version: u64,
        /// Its fleet, as sent.
        fleet: String,
        /// Its environment-spec hash.
        env_hash: u64,
    },
}

impl PolicyGate {
    /// Decodes `payload` and admits it when its fleet, env hash and sizes match, every vector
    /// is consistent and finite, and every action is in range.
    pub fn admit(&self, payload: &[u8]) -> Result<Policy, PolicyRejection> {
        let p: Policy = crate::decode(payload)?;
        if p.fleet == self.fleet
            && p.env_hash == self.env_hash
            && p.is_consistent(self.n_states)
            && p.actions.iter().all(|&a| (a as usize) < self.n_actions)
        {
            Ok(p)
        } else {
            Err(PolicyRejection::Mismatch {
                version: p.version,
                fleet: p.fleet,
                env_hash: p.env_hash,
            })
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn policy(n: usize, action: u16) -> Policy {
        Policy::constant("f", 7, 3, n, action)
    }

    #[test]
    fn the_gate_admits_only_what_fits() {
        let gate = PolicyGate {
            fleet: "f".into(),
            env_hash: 7,
            n_states: 4,
            n_actions: 2,
        };
        let ok = crate::encode(&policy(4, 1)).unwrap();
        assert_eq!(gate.admit(&ok).unwrap().version, 3);
        for bad in [
            policy(5, 1),
            policy(4, 2),
            Policy {
                env_hash: 8,
                ..policy(4, 0)
            },
            Policy {
                fleet: "g".into(),
                ..policy(4, 0)
            },
            Policy {
                values: vec![f64::NAN; 4],
                ..policy(4, 0)
            },
        ] {
            let bytes = crate::encode(&bad).unwrap();
            assert!(matches!(
                gate.admit(&bytes),
                Err(PolicyRejection::Mismatch { .. })
            ));
        }
        assert!(matches!(
            gate.admit(b"junk"),
            Err(PolicyRejection::Undecodable(_))
        ));
    }
}
