//! One serialisable type over the three learners, chosen by name at run time (the learner
//! process and `fig3` pick one from the command line; checkpoints store it whole).

use crate::counts::CountTable;
use crate::error::RamError;
use crate::learner::{Learner, UpdateStats};
use crate::planner::ValueIteration;
use crate::ram::{ActionId, RamSpec};
use crate::ram_rmax::RamRmax;
use crate::rmax::Rmax;
use crate::sc_rmax::{ScRmax, ScRmaxConfig};
use crate::task::EnvSpec;
use crate::transition::Transition;
use serde::{Deserialize, Serialize};
use std::str::FromStr;

/// Which learner to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum LearnerKind {
    /// Plain Rmax.
    Rmax,
    /// SC-Rmax (EM state clustering).
    ScRmax,
    /// RAM-Rmax with the true types.
    Oracle,
}

impl LearnerKind {
    /// Every kind, in report order.
    pub const ALL: [LearnerKind; 3] = [LearnerKind::Rmax, LearnerKind::ScRmax, LearnerKind::Oracle];

    /// The stable name used in files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            LearnerKind::Rmax => "rmax",
            LearnerKind::ScRmax => "sc_rmax",
            LearnerKind::Oracle => "ram_rmax_oracle",
        }
    }
}

impl FromStr for LearnerKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "rmax" => Ok(LearnerKind::Rmax),
            "sc_rmax" | "sc-rmax" | "scrmax" => Ok(LearnerKind::ScRmax),
            "ram_rmax_oracle" | "oracle" | "ram-rmax" => Ok(LearnerKind::Oracle),
            other => Err(format!(
                "unknown learner '{other}' (expected rmax, sc_rmax or oracle)"
            )),
        }
    }
}

/// Parameters shared by every learner so that comparisons are like for like.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LearnerParams {
    /// Known-ness threshold `m`.
    pub m: f64,
    /// SC-Rmax's number of types `K`.
    pub n_types: usize,
    /// SC-Rmax's initialisation seed.
    pub seed: u64,
    /// Planning stopping rule.
    pub vi: ValueIteration,
}

/// Any of the three learners.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum AnyLearner {
    /// Plain Rmax.
    Rmax(Rmax),
    /// SC-Rmax.
    ScRmax(Box<ScRmax>),
    /// The known-type oracle.
    Oracle(RamRmax),
}

impl AnyLearner {
    /// Builds the learner of `kind`. The oracle needs `true_types`.
    pub fn new(
        kind: LearnerKind,
        env: &EnvSpec,
        p: &LearnerParams,
        true_types: Option<&[u32]>,
    ) -> Result<Self, RamError> {
        Ok(match kind {
            LearnerKind::Rmax => AnyLearner::Rmax(Rmax::new(env, p.m, p.vi)),
            LearnerKind::ScRmax => {
                let cfg = ScRmaxConfig {
                    vi: p.vi,
                    ..ScRmaxConfig::new(p.n_types, p.m, p.seed)
                };
                AnyLearner::ScRmax(Box::new(ScRmax::new(env, cfg)?))
            }
            LearnerKind::Oracle => {
                let types = true_types.ok_or_else(|| {
                    RamError::InvalidModel("the oracle needs the true types".into())
                })?;
                AnyLearner::Oracle(RamRmax::new(env, types.to_vec(), p.m, p.vi)?)
            }
        })
    }

    fn inner(&self) -> &dyn Learner {
        match self {
            AnyLearner::Rmax(l) => l,
            AnyLearner::ScRmax(l) => l.as_ref(),
            AnyLearner::Oracle(l) => l,
        }
    }

    fn inner_mut(&mut self) -> &mut dyn Learner {
        match self {
            AnyLearner::Rmax(l) => l,
            AnyLearner::ScRmax(l) => l.as_mut(),
            AnyLearner::Oracle(l) => l,
        }
    }
}

impl Learner for AnyLearner {
    fn name(&self) -> &'static str {
        self.inner().name()
    }
    fn spec(&self) -> &RamSpec {
        self.inner().spec()
    }
    fn observe(&mut self, t: &Transition, weight: f64) -> Result<(), RamError> {
        self.inner_mut().observe(t, weight)
    }
    fn observe_counts(&mut self, counts: &CountTable, weight: f64) -> Result<(), RamError> {
        self.inner_mut().observe_counts(counts, weight)
    }
    fn replace_counts(&mut self, counts: CountTable) -> Result<(), RamError> {
        self.inner_mut().replace_counts(counts)
    }
    fn counts(&self) -> &CountTable {
        self.inner().counts()
    }
    fn update(&mut self) -> UpdateStats {
        self.inner_mut().update()
    }
    fn policy(&self) -> &[ActionId] {
        self.inner().policy()
    }
    fn values(&self) -> &[f64] {
        self.inner().values()
    }
    fn knownness(&self) -> Vec<f64> {
        self.inner().knownness()
    }
    fn types(&self) -> Vec<u32> {
        self.inner().types()
    }
    fn n_types(&self) -> usize {
        self.inner().n_types()
    }
    fn outcome_probs(&self, s: usize, a: usize, out: &mut [f64]) {
        self.inner().outcome_probs(s, a, out)
    }
}
