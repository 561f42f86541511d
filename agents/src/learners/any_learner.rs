//! One serialisable type over the learners, chosen by name at run time (the learner
//! process and `fig3` pick one from the command line; checkpoints store it whole).
//!
//! SC-Rmax comes in two kinds: told `K` ([`LearnerKind::ScRmax`], `K = LearnerParams::n_types`)
//! or learning it ([`LearnerKind::ScRmaxAuto`]). A `--clusters auto|K` option parses into
//! [`Clusters`], and [`Clusters::sc_rmax`] turns it into the kind and parameters to build.

use crate::learners::RamRmax;
use crate::learners::Rmax;
use crate::learners::{Exploration, ExplorationMode, Learner, TypeEvidence, UpdateStats};
use crate::learners::{OutcomeLikelihood, ScRmax, ScRmaxConfig};
use crate::learners::{ScRmaxAuto, ScRmaxAutoConfig};
use crate::model::CountTable;
use crate::model::EnvSpec;
use crate::model::RamError;
use crate::model::Transition;
use crate::planning::Planner;
use crate::planning::ValueIteration;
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
    /// SC-Rmax learning the number of types (CRP mixture, [`crate::learners::ScRmaxAuto`]).
    ScRmaxAuto,
}

impl LearnerKind {
    /// The kinds of the paper's Fig. 3, in report order (SC-Rmax told `K`).
    pub const ALL: [LearnerKind; 3] = [LearnerKind::Rmax, LearnerKind::ScRmax, LearnerKind::Oracle];

    /// The stable name used in files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            LearnerKind::Rmax => "rmax",
            LearnerKind::ScRmax => "sc_rmax",
            LearnerKind::Oracle => "ram_rmax_oracle",
            LearnerKind::ScRmaxAuto => "sc_rmax_auto",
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
            "sc_rmax_auto" | "sc-rmax-auto" => Ok(LearnerKind::ScRmaxAuto),
            other => Err(format!(
                "unknown learner '{other}' (expected rmax, sc_rmax, sc_rmax_auto or oracle)"
            )),
        }
    }
}

/// Parameters shared by every learner so that comparisons are like for like.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LearnerParams {
    /// Known-ness threshold `m`.
    pub m: f64,
    /// SC-Rmax's number of types `K` (unused by [`LearnerKind::ScRmaxAuto`]).
    pub n_types: usize,
    /// SC-Rmax's initialisation seed.
    pub seed: u64,
    /// How the SC-Rmax learners explore (Rmax and the oracle are the standard algorithms and
    /// ignore it).
    pub exploration: ExplorationMode,
    /// Which data tell SC-Rmax's types apart (told `K` and `auto`).
    pub likelihood: OutcomeLikelihood,
    /// Whether `auto` runs the coherence probe (Eq. B3, on categorical outcomes only): it
    /// tells close terrains apart at the cost of a later policy (`docs/exploration.md`).
    /// Told `K` never probes, since it cannot change `K`.
    pub probe: bool,
    /// Planning stopping rule.
    pub vi: ValueIteration,
}

/// How SC-Rmax gets its number of types: told (`K`) or learned (`auto`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Clusters {
    /// `K` types, fixed.
    Fixed(usize),
    /// `K` learned from the data (CRP mixture).
    Auto,
}

impl Clusters {
    /// The SC-Rmax kind for this choice and the parameters to build it with:
    /// `Auto` gives [`LearnerKind::ScRmaxAuto`] and `params` unchanged, `Fixed(k)` gives
    /// [`LearnerKind::ScRmax`] with `n_types = k`.
    pub fn sc_rmax(self, params: LearnerParams) -> (LearnerKind, LearnerParams) {
        match self {
            Clusters::Auto => (LearnerKind::ScRmaxAuto, params),
            Clusters::Fixed(k) => (
                LearnerKind::ScRmax,
                LearnerParams {
                    n_types: k,
                    ..params
                },
            ),
        }
    }
}

impl FromStr for Clusters {
    type Err = String;
    /// `auto`, or a positive number of types.
    fn from_str(s: &str) -> Result<Self, String> {
        if s.eq_ignore_ascii_case("auto") {
            return Ok(Clusters::Auto);
        }
        match s.parse::<usize>() {
            Ok(k) if k > 0 => Ok(Clusters::Fixed(k)),
            _ => Err(format!(
                "--clusters takes 'auto' or a positive number of types (got '{s}')"
            )),
        }
    }
}

impl std::fmt::Display for Clusters {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Clusters::Fixed(k) => write!(f, "{k}"),
            Clusters::Auto => f.write_str("auto"),
        }
    }
}

/// Any of the learners.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum AnyLearner {
    /// Plain Rmax.
    Rmax(Rmax),
    /// SC-Rmax.
    ScRmax(Box<ScRmax>),
    /// The known-type oracle.
    Oracle(RamRmax),
    /// SC-Rmax learning `K`.
    ScRmaxAuto(Box<ScRmaxAuto>),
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
                AnyLearner::ScRmax(Box::new(ScRmax::new(env, sc_rmax_config(p, p.n_types))?))
            }
            LearnerKind::Oracle => {
                let types = true_types.ok_or_else(|| {
                    RamError::InvalidModel("the oracle needs the true types".into())
                })?;
                AnyLearner::Oracle(RamRmax::new(env, types.to_vec(), p.m, p.vi)?)
            }
            LearnerKind::ScRmaxAuto => {
                let defaults = ScRmaxAutoConfig::new(p.m, p.seed);
                let types = sc_rmax_config(p, 1);
                let cfg = ScRmaxAutoConfig {
                    types: if p.probe { types.probing() } else { types },
                    ..defaults
                }
                .with_likelihood(p.likelihood);
                AnyLearner::ScRmaxAuto(Box::new(ScRmaxAuto::new(env, cfg)?))
            }
        })
    }

    fn inner(&self) -> &dyn Learner {
        match self {
            AnyLearner::Rmax(l) => l,
            AnyLearner::ScRmax(l) => l.as_ref(),
            AnyLearner::Oracle(l) => l,
            AnyLearner::ScRmaxAuto(l) => l.as_ref(),
        }
    }

    fn inner_mut(&mut self) -> &mut dyn Learner {
        match self {
            AnyLearner::Rmax(l) => l,
            AnyLearner::ScRmax(l) => l.as_mut(),
            AnyLearner::Oracle(l) => l,
            AnyLearner::ScRmaxAuto(l) => l.as_mut(),
        }
    }
}

/// SC-Rmax's configuration for `n_types` types from `p`, as told `K` and `auto` both use it.
fn sc_rmax_config(p: &LearnerParams, n_types: usize) -> ScRmaxConfig {
    let defaults = ScRmaxConfig::new(n_types, p.m, p.seed);
    ScRmaxConfig {
        vi: p.vi,
        exploration: Exploration::new(p.exploration),
        // The paper's version seeds restarts on every visited state.
        restart_min_samples: match p.exploration {
            ExplorationMode::RmaxState => 0.0,
            ExplorationMode::ModelBonus => defaults.restart_min_samples,
        },
        // ... and plans on each site's own membership.
        neighbour_coupling: match p.exploration {
            ExplorationMode::RmaxState => 0.0,
            ExplorationMode::ModelBonus => defaults.neighbour_coupling,
        },
        ..defaults
    }
    .with_likelihood(p.likelihood)
}

impl Learner for AnyLearner {
    fn name(&self) -> &'static str {
        self.inner().name()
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
    fn planner(&self) -> &Planner {
        self.inner().planner()
    }
    fn known_pairs(&self) -> &[f64] {
        self.inner().known_pairs()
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
    fn type_evidence(&self, s: usize) -> Option<TypeEvidence> {
        self.inner().type_evidence(s)
    }
}
