//! # agents: the pure RL core of snake-rl
//!
//! No I/O and no async: every process (learner, sim workers, the robot bridge) links this.
//! Each folder is one concept and gives every item one public path:
//!
//! - [`model`]: the relocation action model (`eta`, `zeta`), its count tables, transitions,
//!   the task and environment spec, and how real counts correct simulated ones.
//! - [`learners`]: the [`learners::Learner`] interface; Rmax, the RAM-Rmax oracle (true types
//!   given), SC-Rmax (EM state clustering) and SC-Rmax with the number of types learned.
//! - [`clustering`]: the Chinese-restaurant-process mixture of Dirichlet-multinomial types
//!   and farthest-first seeding of cluster centres.
//! - [`planning`]: value iteration with the soft Rmax backup, and a learner's warm planner.
//! - [`envs`]: the environment interface, the paper's grid benchmark, planted models, and the
//!   snake MDP's physics-free geometry, task and gait ([`envs::snake`]).
//! - [`experiment`]: the online learning loop of Fig. 3, its measures and summary statistics.
//! - [`hash`]: FNV-1a fingerprints and independent random-stream seeds.

pub mod clustering;
pub mod envs;
pub mod experiment;
pub mod hash;
pub mod learners;
pub mod model;
pub mod planning;
