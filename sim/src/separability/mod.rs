//! # Separability of the terrains: how many samples per state tell two terrains apart
//!
//! The premise of SC-Rmax on the snake is that the terrain types can be told apart from a
//! state's transitions. This module measures how well, before any learner runs (issue 13,
//! item 1), on the continuous body-frame relocation and on the 27-outcome RAM outcome.
//!
//! - [`sampling`]: relocations on uniform maps of each terrain, keyed by (terrain, action,
//!   heading sector), with random sub-cell starts and headings, a random primitive before
//!   each measured one, and wall-touching samples dropped.
//! - [`chernoff`]: the Chernoff information `C = max_λ −ln ∫ p^λ q^(1−λ)` of two
//!   Gaussian fits (full and diagonal covariance) and of two smoothed histograms, for one
//!   action and for a uniformly random action, and the implied samples `n = ln(1/δ) / C`.
//! - [`motion`]: per terrain and primitive the mean relocation, its spread and the fraction
//!   of "stay" outcomes.
//! - [`report`]: the serde report: the motion, per pair the measures pooled and per sector,
//!   and each terrain's split-half noise floor.
//! - `table`: the report as readable tables (its `Display`).
//!
//! Run it as `cargo run --release -p sim --bin separability -- --json PATH`
//! (docs/separability.md has the measured numbers).

pub mod chernoff;
pub mod motion;
pub mod report;
pub mod sampling;
mod table;

pub use report::SeparabilityReport;
pub use sampling::{sample_terrains, SamplingPlan};
