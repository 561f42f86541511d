//! The snake MDP as the bridge acts in it: the learner's env spec, the grid, the primitives
//! and the discretisation of a pose, all from the task part of the sim config
//! (`agents::envs::snake`), so the Pi build links no physics.

use agents::envs::snake::{OnCellRule, PrimitiveSet, SnakeGrid, SnakeTaskConfig};
use agents::model::{EnvSpec, StateId};
use std::path::Path;

pub use agents::envs::snake::Pose2;

/// The MDP of a sim config's task: what the control loop needs to act and to observe outcomes.
#[derive(Debug, Clone)]
pub struct RobotMdp {
    /// The learner's env spec (its hash is checked against every policy).
    pub spec: EnvSpec,
    /// The cells and headings of the states.
    pub grid: SnakeGrid,
    /// Cell side, m.
    pub cell_m: f64,
    /// The actions.
    pub primitives: PrimitiveSet,
    /// When a relocation is evidence of its start cell's terrain.
    pub on_cell: OnCellRule,
}

impl RobotMdp {
    /// The MDP of the sim config at `path` (the learner's `--sim-config`), or of the
    /// built-in one.
    pub fn load(path: Option<&Path>) -> anyhow::Result<Self> {
        Ok(Self::of(&SnakeTaskConfig::load_or_default(path)?))
    }

    /// The MDP of a task.
    pub fn of(task: &SnakeTaskConfig) -> Self {
        RobotMdp {
            spec: task.spec(),
            grid: task.grid,
            cell_m: task.cell_m,
            primitives: task.mdp.primitives.clone(),
            on_cell: task.mdp.on_cell,
        }
    }

    /// The state of a pose: its cell (the nearest one outside the grid) and its heading
    /// sector (the nearest quarter turn).
    pub fn discretise(&self, pose: Pose2) -> StateId {
        self.grid.discretise(self.cell_m, pose)
    }
}

#[cfg(all(test, feature = "virtual"))]
mod tests {
    use super::*;
    use sim::config::SimConfig;
    use sim::terrain::{Terrain, TerrainType};

    #[test]
    fn discretise_matches_the_sims_cells_and_spec() {
        let sim = SimConfig::default();
        let mdp = RobotMdp::of(&sim.task());
        assert_eq!(mdp.spec.fingerprint(), sim.task().spec().fingerprint());
        let arena = Terrain::uniform(&sim.terrain, TerrainType::Carpet);
        let (w, h) = arena.extent();
        for i in 0..40 {
            for j in 0..40 {
                let pose = Pose2 {
                    x: -0.3 * w + 1.6 * w * i as f64 / 39.0,
                    y: -0.3 * h + 1.6 * h * j as f64 / 39.0,
                    theta: -7.0 + 14.0 * ((i * 40 + j) as f64 / 1599.0),
                };
                let (cx, cy) = arena.cell_of(pose.x, pose.y);
                let c = mdp.grid.decode(mdp.discretise(pose));
                assert_eq!((c.x, c.y), (cx, cy), "{pose:?}");
            }
        }
    }
}
