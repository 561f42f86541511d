//! The task the robot is given: rewards and terminal states. The learner knows the task
//! (where the goal and hazards are) but not the dynamics (the terrain types and their
//! outcome models); this is the RAM-Rmax setting of Leffler et al. (2007).

use crate::hash::Fnv1a;
use crate::model::RamError;
use crate::model::{Ram, RamSpec, Sites, StateId};
use serde::{Deserialize, Serialize};

/// Rewards `r(s, a, s') = step + on_enter[s']`, terminal states (the episode ends on entry,
/// `V(terminal) = 0`) and the start state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Task {
    /// Reward received on entering each state (goal cells positive, hazards negative).
    pub on_enter: Vec<f64>,
    /// Reward of every step.
    pub step: f64,
    /// States whose entry ends the episode.
    pub terminal: Vec<bool>,
    /// Where each episode starts.
    pub start: StateId,
    /// Discount factor `gamma` in `[0, 1)`.
    pub gamma: f64,
}

impl Task {
    /// Checks the task against the model's sizes, and that every number is finite.
    pub fn validate(&self, spec: &RamSpec) -> Result<(), RamError> {
        if self.on_enter.len() != spec.n_states || self.terminal.len() != spec.n_states {
            return Err(RamError::ShapeMismatch {
                expected: format!("{} states", spec.n_states),
                got: format!(
                    "{} rewards, {} terminal flags",
                    self.on_enter.len(),
                    self.terminal.len()
                ),
            });
        }
        spec.check_state(self.start)?;
        for &r in self.on_enter.iter().chain([&self.step]) {
            if !r.is_finite() {
                return Err(RamError::NotFinite {
                    what: "reward",
                    value: r,
                });
            }
        }
        if !(0.0..1.0).contains(&self.gamma) {
            return Err(RamError::InvalidModel(format!(
                "gamma {} outside [0, 1)",
                self.gamma
            )));
        }
        Ok(())
    }

    /// The largest one-step reward `R_max`, used by the Rmax bonus `R_max / (1 - gamma)`.
    pub fn r_max(&self) -> f64 {
        self.step + self.on_enter.iter().cloned().fold(0.0, f64::max)
    }

    /// The reward of relocating into `next`.
    #[inline]
    pub fn reward(&self, next: usize) -> f64 {
        self.step + self.on_enter[next]
    }
}

/// Everything a process needs to agree on an environment: the relocation structure and the
/// task. Its [`fingerprint`](EnvSpec::fingerprint) is the environment-spec hash on the wire.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EnvSpec {
    /// A human-readable name, for example `grid16`.
    pub name: String,
    /// The relocation structure.
    pub ram: Ram,
    /// The rewards and start state.
    pub task: Task,
    /// Which states share a latent type ([`Sites::per_state`] unless the environment says).
    pub sites: Sites,
    /// A digest of what the actions and outcomes mean beyond `ram`: on the snake, the motion
    /// primitives, their hold and settle, the cell size and the on-cell rule. Two fleets whose
    /// tables agree but whose primitives differ gather data that must not mix. 0 where the
    /// tables say it all (the grid).
    pub action_semantics: u64,
}

impl EnvSpec {
    /// Builds and validates a spec.
    pub fn new(name: impl Into<String>, ram: Ram, task: Task) -> Result<Self, RamError> {
        task.validate(ram.spec())?;
        Ok(EnvSpec {
            name: name.into(),
            sites: Sites::per_state(ram.spec().n_states),
            ram,
            task,
            action_semantics: 0,
        })
    }

    /// The same spec with the action-semantics digest `digest` ([`Self::action_semantics`]).
    pub fn with_action_semantics(self, digest: u64) -> Self {
        EnvSpec {
            action_semantics: digest,
            ..self
        }
    }

    /// The same spec with states grouped into `sites` (one per state).
    pub fn with_sites(mut self, sites: Sites) -> Result<Self, RamError> {
        if sites.n_states() != self.ram.spec().n_states {
            return Err(RamError::ShapeMismatch {
                expected: format!("{} states", self.ram.spec().n_states),
                got: format!("sites for {} states", sites.n_states()),
            });
        }
        self.sites = sites;
        Ok(self)
    }

    /// A stable 64-bit hash of the name, the tables, the task, the sites (when they group
    /// states) and the action semantics (when not 0).
    pub fn fingerprint(&self) -> u64 {
        let mut h = Fnv1a::default();
        h.write(self.name.as_bytes());
        h.write(&self.ram.fingerprint().to_le_bytes());
        for r in self
            .task
            .on_enter
            .iter()
            .chain([&self.task.step, &self.task.gamma])
        {
            h.write(&r.to_bits().to_le_bytes());
        }
        for &t in &self.task.terminal {
            h.write(&[t as u8]);
        }
        h.write(&self.task.start.to_le_bytes());
        if !self.sites.is_per_state() {
            for s in 0..self.sites.n_states() {
                h.write(&(self.sites.site(s) as u32).to_le_bytes());
                h.write(&[self.sites.frame(s) as u8]);
            }
        }
        if self.action_semantics != 0 {
            h.write(&self.action_semantics.to_le_bytes());
        }
        h.finish()
    }
}
