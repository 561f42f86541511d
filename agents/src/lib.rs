//! # agents: the pure RL core of snake-rl
//!
//! No I/O and no async: every process (learner, sim workers, the robot bridge) links this.
//!
//! - [`ram`]: the relocation action model (`eta`, `zeta`), [`counts`]: its sufficient statistics.
//! - [`learner`]: the shared interface; [`rmax`], [`ram_rmax`] (the known-type oracle) and
//!   [`sc_rmax`] (EM state clustering) implement it; [`sc_rmax_auto`] learns the number of
//!   types too ([`crp`]: a Chinese-restaurant-process mixture of [`dirichlet_multinomial`] types).
//! - [`planner`]: value iteration with the soft Rmax backup.
//! - [`gait`]: the paper's Eq. 1 and the motion primitives.
//! - [`grid`]: the paper's 16x16 grid benchmark; [`metrics`]: model error and clustering scores.

pub mod any_learner;
pub mod bounds;
pub mod counts;
pub mod crp;
pub mod dirichlet_multinomial;
pub mod env;
pub mod error;
pub mod experiment;
pub mod gait;
pub mod grid;
pub mod learner;
pub mod metrics;
pub mod plan_state;
pub mod planner;
pub mod ram;
pub mod ram_rmax;
pub mod rmax;
pub mod sampling;
pub mod sc_rmax;
pub mod sc_rmax_auto;
pub mod seeding;
pub mod synthetic;
pub mod task;
pub mod transition;

pub use any_learner::{AnyLearner, Clusters, LearnerKind, LearnerParams};
pub use counts::CountTable;
pub use env::{Environment, Step};
pub use error::RamError;
pub use learner::{Learner, UpdateStats};
pub use ram::{ActionId, OutcomeId, Ram, RamSpec, StateId};
pub use task::{EnvSpec, Task};
pub use transition::Transition;
