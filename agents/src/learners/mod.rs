//! Model-based learners over a relocation action model, behind one [`Learner`] interface.
//!
//! [`Rmax`] (Brafman & Tennenholtz 2002) counts per state-action; [`RamRmax`] is RAM-Rmax
//! with the true types given (the oracle, the floor no type learner can beat); [`ScRmax`]
//! learns the types by EM state clustering; [`ScRmaxAuto`] learns how many there are too.
//! [`AnyLearner`] picks one by name at run time. Every learner calls a pair known after the
//! same threshold `m` ([`l1_known_threshold`]); the SC-Rmax learners explore by
//! [`Exploration`].

mod any_learner;
mod bounds;
mod exploration;
mod learner;
mod planning_tables;
mod ram_rmax;
mod rmax;
mod sc_rmax;
mod sc_rmax_auto;

pub use any_learner::{AnyLearner, Clusters, LearnerKind, LearnerParams};
pub use bounds::{default_known_threshold, l1_known_threshold, KNOWN_DELTA, KNOWN_EPSILON};
pub use exploration::{
    Exploration, ExplorationMode, ExplorationRule, TypeEvidence, NOT_IDENTIFIED,
};
pub use learner::{Learner, UpdateStats};
pub use planning_tables::PlanningTables;
pub use ram_rmax::RamRmax;
pub use rmax::Rmax;
pub use sc_rmax::{argmax, OutcomeLikelihood, ScRmax, ScRmaxConfig};
pub use sc_rmax_auto::{ScRmaxAuto, ScRmaxAutoConfig};
