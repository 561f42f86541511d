//! The task of the snake MDP as a config file gives it: the grid and the `mdp` section
//! (motion primitives, start, goals, hazards, rewards, discount). This is the physics-free
//! part of a sim config file (`sim/config/snake.default.json`): the learner and the robot
//! bridge read it to build the environment spec without linking any physics, and `sim`'s
//! full `SimConfig` holds the same sections and validates them with the same rules.

use super::gait::PrimitiveSet;
use super::geometry::{CellState, Pose2, SnakeGrid, HEADING_SECTORS};
use super::on_cell::OnCellRule;
use crate::hash::Fnv1a;
use crate::model::{EnvSpec, StateId, Task};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Why a configuration was rejected.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("reading {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// The JSON did not parse or did not match the schema.
    #[error("parsing config: {0}")]
    Parse(#[from] serde_json::Error),
    /// A value is out of its range.
    #[error("invalid config: {0}")]
    Invalid(String),
    /// A config file that did not parse or validate.
    #[error("sim config {path}: {source}")]
    InFile {
        /// The file.
        path: String,
        /// What was wrong with it.
        source: Box<ConfigError>,
    },
}

fn invalid(msg: impl Into<String>) -> ConfigError {
    ConfigError::Invalid(msg.into())
}

/// Reads a config file; every error names the file.
pub fn read_config_file<T>(
    path: &Path,
    parse: impl FnOnce(&str) -> Result<T, ConfigError>,
) -> Result<T, ConfigError> {
    let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
        path: path.display().to_string(),
        source,
    })?;
    parse(&text).map_err(|e| ConfigError::InFile {
        path: path.display().to_string(),
        source: Box::new(e),
    })
}

/// The task and the action set of the snake MDP.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MdpConfig {
    /// The motion primitives (gait frequency, phase delay, hold time, (A, phi) pairs).
    pub primitives: PrimitiveSet,
    /// Start cell `[x, y]`.
    pub start_cell: [usize; 2],
    /// Start heading sector (0 = +x, 1 = +y, 2 = -x, 3 = -y).
    pub start_heading: usize,
    /// Uniform jitter of the start position, as a fraction of a cell (0 = the cell centre).
    pub start_jitter: f64,
    /// Goal cells `[x, y]`: entering one ends the episode.
    pub goals: Vec<[usize; 2]>,
    /// Hazard cells `[x, y]`: entering one costs `hazard_reward`.
    pub hazards: Vec<[usize; 2]>,
    /// Reward on entering a goal cell.
    pub goal_reward: f64,
    /// Reward on entering a hazard cell.
    pub hazard_reward: f64,
    /// Reward of every step.
    pub step_reward: f64,
    /// Discount factor.
    pub gamma: f64,
    /// When a relocation is evidence of its start cell's terrain ([`OnCellRule`]).
    pub on_cell: OnCellRule,
}

impl Default for MdpConfig {
    fn default() -> Self {
        MdpConfig {
            primitives: PrimitiveSet::standard(),
            start_cell: [1, 1],
            start_heading: 0,
            start_jitter: 0.3,
            goals: vec![[6, 6]],
            hazards: vec![[3, 4], [4, 3]],
            goal_reward: 1.0,
            hazard_reward: -0.5,
            step_reward: -0.01,
            gamma: 0.95,
            on_cell: OnCellRule::default(),
        }
    }
}

impl MdpConfig {
    /// Rejects an empty action set, a non-positive hold, a settle outside `[0, hold]`, a
    /// start jitter outside `[0, 1]` and cells or headings outside the `nx x ny` grid.
    pub fn validate(&self, grid: SnakeGrid) -> Result<(), ConfigError> {
        let d = self.primitives.duration_s;
        if !(d.is_finite() && d > 0.0) {
            return Err(invalid(format!(
                "mdp.primitives.duration_s = {d} must be finite and > 0"
            )));
        }
        let settle = self.primitives.settle_s;
        if !(settle.is_finite() && (0.0..=d).contains(&settle)) {
            return Err(invalid(format!(
                "mdp.primitives.settle_s = {settle} must be finite, >= 0 and at most the hold"
            )));
        }
        let j = self.start_jitter;
        if !(j.is_finite() && (0.0..=1.0).contains(&j)) {
            return Err(invalid(format!("mdp.start_jitter = {j} must be in [0, 1]")));
        }
        if self.primitives.is_empty() {
            return Err(invalid("mdp.primitives is empty"));
        }
        if grid.nx == 0 || grid.ny == 0 {
            return Err(invalid("the terrain grid is empty"));
        }
        for c in self
            .goals
            .iter()
            .chain(&self.hazards)
            .chain([&self.start_cell])
        {
            if c[0] >= grid.nx || c[1] >= grid.ny {
                return Err(invalid(format!("cell {c:?} outside the grid")));
            }
        }
        if self.start_heading >= HEADING_SECTORS {
            return Err(invalid("mdp.start_heading must be 0..4"));
        }
        self.on_cell.validate().map_err(invalid)
    }
}

/// The snake MDP's task as a sim config file states it: the grid (`terrain.nx`,
/// `terrain.ny`, `terrain.cell_m`) and the `mdp` section. Other sections of the file (the
/// physics) are left to `sim`.
#[derive(Debug, Clone, PartialEq)]
pub struct SnakeTaskConfig {
    /// The cell grid.
    pub grid: SnakeGrid,
    /// Cell side, m.
    pub cell_m: f64,
    /// Primitives, start, goals, hazards and rewards.
    pub mdp: MdpConfig,
}

/// The sections of a sim config file that [`SnakeTaskConfig`] reads.
#[derive(Deserialize)]
struct TaskFile {
    #[serde(default)]
    terrain: GridSection,
    #[serde(default)]
    mdp: MdpConfig,
}

/// `terrain.nx`, `terrain.ny` and `terrain.cell_m` of a sim config file.
#[derive(Deserialize)]
#[serde(default)]
struct GridSection {
    nx: usize,
    ny: usize,
    cell_m: f64,
}

impl Default for GridSection {
    fn default() -> Self {
        let t = SnakeTaskConfig::default();
        GridSection {
            nx: t.grid.nx,
            ny: t.grid.ny,
            cell_m: t.cell_m,
        }
    }
}

impl Default for SnakeTaskConfig {
    /// The built-in 8 x 8 grid of 1 m cells and [`MdpConfig::default`] (the cell size is
    /// explained at `sim::config::TerrainConfig::cell_m`).
    fn default() -> Self {
        SnakeTaskConfig {
            grid: SnakeGrid { nx: 8, ny: 8 },
            cell_m: 1.0,
            mdp: MdpConfig::default(),
        }
    }
}

impl SnakeTaskConfig {
    /// Parses and validates the task sections of a sim config's JSON.
    pub fn from_json(text: &str) -> Result<Self, ConfigError> {
        let f: TaskFile = serde_json::from_str(text)?;
        let t = SnakeTaskConfig {
            grid: SnakeGrid {
                nx: f.terrain.nx,
                ny: f.terrain.ny,
            },
            cell_m: f.terrain.cell_m,
            mdp: f.mdp,
        };
        t.validate()?;
        Ok(t)
    }

    /// [`Self::from_json`] of a file (errors name it), or the built-in task without one.
    pub fn load_or_default(path: Option<&Path>) -> Result<Self, ConfigError> {
        path.map_or_else(
            || Ok(Self::default()),
            |p| read_config_file(p, Self::from_json),
        )
    }

    /// Whether the relocation from `start` to `end` is off its start cell
    /// ([`OnCellRule::off_cell`] with this grid and `mdp.on_cell`).
    pub fn off_cell(&self, start: Pose2, end: Pose2) -> bool {
        self.mdp
            .on_cell
            .off_cell(self.grid, self.cell_m, start, end)
    }

    /// Rejects a non-positive cell size and everything [`MdpConfig::validate`] rejects.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if !(self.cell_m.is_finite() && self.cell_m > 0.0) {
            return Err(invalid(format!(
                "terrain.cell_m = {} must be finite and > 0",
                self.cell_m
            )));
        }
        self.mdp.validate(self.grid)
    }

    /// The environment spec of the snake MDP: the name `snake-NXxNY`, `eta` over the grid and
    /// the task (goal cells terminal, hazards and goals rewarded on entry, a step cost), the
    /// cells as sites with the heading as frame ([`SnakeGrid::sites`]), and the action
    /// semantics ([`Self::action_semantics`]). The terrain layout and the physics stay
    /// hidden: every layout of one grid, and the real robot, share one environment-spec hash.
    pub fn spec(&self) -> EnvSpec {
        let grid = self.grid;
        let m = &self.mdp;
        let n = grid.n_states();
        let mut on_enter = vec![0.0; n];
        let mut terminal = vec![false; n];
        for s in 0..n as StateId {
            let c = grid.decode(s);
            if m.hazards.contains(&[c.x, c.y]) {
                on_enter[s as usize] = m.hazard_reward;
            }
            if m.goals.contains(&[c.x, c.y]) {
                on_enter[s as usize] = m.goal_reward;
                terminal[s as usize] = true;
            }
        }
        let start = grid.encode(CellState {
            x: m.start_cell[0],
            y: m.start_cell[1],
            heading: m.start_heading,
        });
        let task = Task {
            on_enter,
            step: m.step_reward,
            terminal,
            start,
            gamma: m.gamma,
        };
        let name = format!("snake-{}x{}", grid.nx, grid.ny);
        EnvSpec::new(name, grid.ram(m.primitives.len()), task)
            .and_then(|spec| spec.with_sites(grid.sites()))
            .expect("a validated config gives a valid task")
            .with_action_semantics(self.action_semantics())
    }

    /// FNV-1a of the JSON of the cell size, the primitive set (gait, hold, settle, every
    /// `(A, phi)`) and the on-cell rule: what a transition's action and outcome mean. Never 0.
    pub fn action_semantics(&self) -> u64 {
        let what = (self.cell_m, &self.mdp.primitives, &self.mdp.on_cell);
        let json = serde_json::to_vec(&what).expect("numbers and lists serialise");
        let mut h = Fnv1a::default();
        h.write(&json);
        h.finish().max(1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::envs::snake::N_OUTCOMES;

    #[test]
    fn spec_marks_goals_terminal_and_hazards_negative() {
        let spec = SnakeTaskConfig::default().spec();
        let g = SnakeGrid { nx: 8, ny: 8 };
        let goal = g.encode(CellState {
            x: 6,
            y: 6,
            heading: 3,
        }) as usize;
        let hazard = g.encode(CellState {
            x: 3,
            y: 4,
            heading: 0,
        }) as usize;
        assert!(spec.task.terminal[goal] && spec.task.on_enter[goal] > 0.0);
        assert!(!spec.task.terminal[hazard] && spec.task.on_enter[hazard] < 0.0);
        assert_eq!(spec.ram.spec().n_outcomes, N_OUTCOMES);
        assert_eq!(spec.ram.spec().n_actions, 9);
    }

    #[test]
    fn physics_sections_are_left_to_sim_and_bad_task_values_fail() {
        let t = SnakeTaskConfig::from_json(r#"{"dt_s": 0.002, "terrain": {"nx": 5, "layout": {"seeded": {"seed": 1, "patches": 2}}}, "mdp": {"goals": [[4, 4]]}}"#).unwrap();
        assert_eq!(t.grid, SnakeGrid { nx: 5, ny: 8 });
        assert_eq!(t.mdp.goals, vec![[4, 4]]);
        for bad in [
            r#"{"terrain": {"nx": 0}}"#,
            r#"{"mdp": {"goals": [[99, 0]]}}"#,
            r#"{"mdp": {"start_heading": 4}}"#,
            r#"{"terrain": {"cell_m": -1}}"#,
        ] {
            assert!(
                matches!(
                    SnakeTaskConfig::from_json(bad),
                    Err(ConfigError::Invalid(_))
                ),
                "{bad}"
            );
        }
    }

    #[test]
    fn the_spec_hash_covers_what_an_action_means_and_not_the_terrain() {
        let base = r#"{"terrain": {"layout": {"seeded": {"seed": 1, "patches": 2}}}}"#;
        let hash = |json: &str| {
            SnakeTaskConfig::from_json(json)
                .unwrap()
                .spec()
                .fingerprint()
        };
        let reference = hash(base);
        // Another terrain layout and other physics: the same fleet, as sim and the real
        // robot are.
        let same =
            r#"{"dt_s": 0.004, "terrain": {"layout": {"seeded": {"seed": 9, "patches": 5}}}}"#;
        assert_eq!(hash(same), reference);
        // The same tables, but other actions or outcomes: another environment.
        let mut primitives = serde_json::to_value(PrimitiveSet::standard()).unwrap();
        primitives["duration_s"] = serde_json::json!(3.0);
        let longer_hold = serde_json::json!({ "mdp": { "primitives": primitives } }).to_string();
        let mut primitives = serde_json::to_value(PrimitiveSet::standard()).unwrap();
        primitives["primitives"][0]["amplitude"] = serde_json::json!(0.5);
        let other_amplitude =
            serde_json::json!({ "mdp": { "primitives": primitives } }).to_string();
        let other_rule = r#"{"mdp": {"on_cell": {"min_share": 0.8}}}"#.to_owned();
        for other in [
            longer_hold,
            other_amplitude,
            other_rule,
            r#"{"terrain": {"cell_m": 0.5}}"#.to_owned(),
        ] {
            let t = SnakeTaskConfig::from_json(&other).unwrap();
            assert_eq!(
                t.spec().ram,
                SnakeTaskConfig::default().spec().ram,
                "{other}"
            );
            assert_ne!(t.spec().fingerprint(), reference, "{other}");
        }
    }
}
