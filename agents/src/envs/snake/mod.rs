//! The snake MDP without physics: what the learner and the robot bridge need of it.
//!
//! - **States** `(cell x, cell y, heading sector)` on a grid ([`SnakeGrid`]).
//! - **Actions**: the motion primitives of the paper's Eq. 1 gait ([`PrimitiveSet`]), each
//!   held for its duration with the gait's clock restarted.
//! - **Outcomes**: the body-frame [`Relocation`] `(forward, lateral, turn)`, each in
//!   `{-1, 0, +1}`: 27 outcomes, `o = 9 (forward + 1) + 3 (lateral + 1) + (turn + 1)`.
//! - **Task**: goal cells (terminal), hazard cells and a step cost ([`SnakeTaskConfig`]).
//!
//! The physics that produces the relocations (Rapier, terrain, friction) is `sim`'s.

mod gait;
mod geometry;
mod on_cell;
mod relocation;
mod task;

pub use gait::{duty_cycle, duty_cycles, GaitParams, MotionPrimitive, PrimitiveSet, N_LINKS};
pub use geometry::{CellState, Pose2, SnakeGrid, HEADING_SECTORS};
pub use on_cell::{OnCellRule, CHORD_POINTS};
pub use relocation::{Relocation, N_OUTCOMES};
pub use task::{read_config_file, ConfigError, MdpConfig, SnakeTaskConfig};
