//! The policy maker: the agent plus the policy version sequence. It replaces the agent's
//! counts with the merged ones, runs its update (EM for SC-Rmax, then value iteration) and
//! turns the result into the next versioned [`Policy`].

use agents::learners::{AnyLearner, Learner};
use agents::model::CountTable;
use keyexprs::{Policy, SCHEMA_VERSION};

/// What the ingest side hands over for one new policy.
#[derive(Debug, Clone)]
pub struct PolicyRequest {
    /// The sim and real counts, merged by the sim-to-real rule.
    pub counts: CountTable,
    /// Sim transitions behind it.
    pub sim_transitions: u64,
    /// Real transitions behind it.
    pub real_transitions: u64,
}

/// The agent and the version sequence.
#[derive(Debug, Clone)]
pub struct PolicyMaker {
    agent: AnyLearner,
    version: u64,
    fleet: String,
    env_hash: u64,
}

impl PolicyMaker {
    /// A policy maker whose next policy is `last_version + 1`.
    pub fn new(agent: AnyLearner, last_version: u64, fleet: String, env_hash: u64) -> Self {
        PolicyMaker {
            agent,
            version: last_version,
            fleet,
            env_hash,
        }
    }

    /// The agent.
    pub fn agent(&self) -> &AnyLearner {
        &self.agent
    }

    /// The last version made.
    pub fn version(&self) -> u64 {
        self.version
    }

    /// Updates the agent from `req` and returns the next policy.
    pub fn next_policy(&mut self, req: PolicyRequest) -> anyhow::Result<Policy> {
        self.agent
            .replace_counts(req.counts)
            .map_err(|e| anyhow::anyhow!("merged counts refused by the agent: {e}"))?;
        let stats = self.agent.update();
        self.version += 1;
        tracing::debug!(
            version = self.version,
            em_sweeps = stats.em_sweeps,
            plan_sweeps = stats.plan_sweeps,
            residual = stats.residual,
            "planned"
        );
        Ok(Policy {
            schema_version: SCHEMA_VERSION,
            fleet: self.fleet.clone(),
            env_hash: self.env_hash,
            version: self.version,
            agent: self.agent.name().to_owned(),
            actions: self.agent.policy().to_vec(),
            values: self.agent.values().to_vec(),
            knownness: self.agent.knownness().iter().map(|&k| k as f32).collect(),
            types: self.agent.types(),
            n_types: self.agent.n_types() as u32,
            sim_transitions: req.sim_transitions,
            real_transitions: req.real_transitions,
            issued_at_unix_ms: keyexprs::unix_ms(),
        })
    }
}
