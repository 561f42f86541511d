//! # sim: the four-link soft snake in Rapier, and the snake MDP
//!
//! - [`config`]: every parameter, loaded from JSON with documented defaults.
//! - [`terrain`]: the grid of typed cells (the hidden types of the RAM) and the arena walls.
//! - [`friction`]: the anisotropic Coulomb law of Hu et al. (2009), capped per step.
//! - [`snake`]: the body (rigid segments on revolute impulse joints), PWM and chamber
//!   dynamics driven by the Eq. 1 gait, and the validation curvature wave.
//! - [`world`]: many isolated snakes per Rapier world, worlds on several threads.
//! - [`sensors`]: noisy per-link curvature sensors.
//! - [`separability`]: how many samples per state tell two terrains apart (the
//!   `separability` benchmark).
//! - [`type_map`] (feature `cli`): SC-Rmax learning the terrain map on the physics MDP (the
//!   `snake-types` benchmark).
//! - [`reference`] (feature `cli`): the physics MDP's `P(o | s, a)` estimated by sampling,
//!   and learners scored against it (the `snake-fig` benchmark).
//! - [`mdp`]: the snake MDP stepped by physics ([`mdp::SnakeMdp`]; [`mdp::MultiSnakeMdp`] for
//!   many snakes in one world). Its geometry, task and gait are `agents::envs::snake`'s.
//! - [`worker`] (feature `worker`): the `sim-worker` process.

pub mod config;
pub mod friction;
pub mod mdp;
#[cfg(feature = "cli")]
pub mod reference;
#[cfg(feature = "cli")]
pub mod render;
pub mod sensors;
pub mod separability;
pub mod snake;
pub mod terrain;
#[cfg(feature = "cli")]
pub mod type_map;
#[cfg(feature = "worker")]
pub mod worker;
pub mod world;
