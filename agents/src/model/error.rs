//! Typed errors of the RL core. Nothing in this crate panics on bad input: every check
//! that can fail on data from outside returns one of these.

use thiserror::Error;

/// What was wrong with an input to the RL core.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum RamError {
    /// A state index at or past the number of states.
    #[error("state {state} out of range (the model has {n_states} states)")]
    StateOutOfRange {
        /// The offending index.
        state: u32,
        /// How many states there are.
        n_states: usize,
    },
    /// An action index at or past the number of actions.
    #[error("action {action} out of range (the model has {n_actions} actions)")]
    ActionOutOfRange {
        /// The offending index.
        action: u16,
        /// How many actions there are.
        n_actions: usize,
    },
    /// An outcome index at or past the number of outcomes.
    #[error("outcome {outcome} out of range (the model has {n_outcomes} outcomes)")]
    OutcomeOutOfRange {
        /// The offending index.
        outcome: u16,
        /// How many outcomes there are.
        n_outcomes: usize,
    },
    /// A reward or weight that is NaN or infinite.
    #[error("{what} is not finite ({value})")]
    NotFinite {
        /// Which quantity.
        what: &'static str,
        /// Its value.
        value: f64,
    },
    /// A value outside the range the model accepts.
    #[error("{what} is {value}, beyond its bound {bound}")]
    OutOfBounds {
        /// Which quantity.
        what: &'static str,
        /// Its value.
        value: f64,
        /// The largest magnitude accepted.
        bound: f64,
    },
    /// A weight that is negative.
    #[error("weight {0} is negative")]
    NegativeWeight(f64),
    /// Two tables that must have the same shape do not.
    #[error("table shape mismatch: expected {expected}, got {got}")]
    ShapeMismatch {
        /// The shape the receiver has, as `SxAxH` or a length.
        expected: String,
        /// The shape that arrived.
        got: String,
    },
    /// A model definition that is inconsistent (an eta entry out of range, empty sets ...).
    #[error("invalid model: {0}")]
    InvalidModel(String),
}
