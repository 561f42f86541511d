//! The environment interface that every data source implements: the grid benchmark here,
//! the Rapier snake MDP in `sim`, the robot through the bridge.

use crate::model::EnvSpec;
use crate::model::Transition;
use crate::model::{ActionId, StateId};

/// One step's result.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step {
    /// What was observed.
    pub transition: Transition,
    /// The state after the step (already reset to the start when the episode ended).
    pub next: StateId,
    /// Whether the step entered a terminal state (the episode ended and was reset).
    pub done: bool,
}

/// An episodic environment over a relocation action model.
pub trait Environment {
    /// The model structure and task, shared with the learner.
    fn spec(&self) -> &EnvSpec;
    /// The current state.
    fn state(&self) -> StateId;
    /// Acts with `action` from the current state. An action out of range is treated as an
    /// error by the caller before it gets here; implementations may clamp it.
    fn step(&mut self, action: ActionId) -> Step;
}
