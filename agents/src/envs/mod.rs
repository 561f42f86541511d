//! Where transitions come from: the [`Environment`] interface, the paper's grid benchmark
//! ([`GridWorld`]), planted models for tests and benchmarks ([`PlantedModel`]), the snake
//! MDP's physics-free part ([`snake`]), and the fleet's choice of environment ([`EnvArgs`]).

#[cfg(feature = "cli")]
mod env_args;
mod environment;
mod grid;
mod sampling;
pub mod snake;
mod synthetic;

#[cfg(feature = "cli")]
pub use env_args::{EnvArgs, EnvKind};
pub use environment::{Environment, Step};
pub use grid::{GridConfig, GridTerrain, GridWorld, MOVES, STAY, TERRAINS};
pub use sampling::{categorical, standard_normal};
pub use synthetic::{heading_grid, PlantedModel};
