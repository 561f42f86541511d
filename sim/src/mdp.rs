//! The snake MDP stepped by physics: many snakes in one Rapier world, each acting on the
//! discrete relocation action model of `agents::envs::snake`.
//!
//! After each held primitive the snake's pose is discretised on its grid and the observed
//! outcome is `zeta(s, s')`. The transition also carries the body's continuous
//! [`agents::model::Displacement`] over the primitive (centre of mass and chord heading, in
//! the start pose's frame) and whether a wall pushed the body meanwhile. A relocation longer
//! than one cell (or a half turn) is saturated and counted in [`MdpStats::saturated`]: then
//! `eta(s, o)` is the nearest representable state, while the reported next state is always
//! the true discretised pose. The physical arena has walls at the grid edge too (see
//! `Terrain::wall_force`), so a snake at a wall observes the same clamped relocation as
//! `eta`. Rewards come from the task of the config (`SimConfig::task`); the terrain types
//! stay hidden.

use crate::config::SimConfig;
use crate::sensors::CurvatureSensor;
use crate::terrain::Terrain;
use crate::world::SnakeWorld;
use agents::envs::snake::{ConfigError, Pose2, SnakeGrid, N_LINKS};
use agents::envs::{Environment, Step};
use agents::hash::stream_seed;
use agents::model::{ActionId, EnvSpec, StateId, Transition};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::{FRAC_PI_2, FRAC_PI_4};
use std::sync::Arc;

/// Counters of the snakes' steps.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct MdpStats {
    /// Transitions produced.
    pub transitions: u64,
    /// Transitions whose relocation had to be saturated (see the module docs).
    pub saturated: u64,
    /// Episodes ended at a goal.
    pub episodes: u64,
    /// Actions out of range, clamped to the last primitive.
    pub bad_actions: u64,
}

/// Many snakes stepping the MDP in lockstep in one Rapier world.
///
/// Snake `k`'s randomness (start jitter, sensor noise) comes from its own stream seeded by
/// `(seed, k)`, so snake `k` follows the same trajectory whatever the batch size.
pub struct MultiSnakeMdp {
    spec: EnvSpec,
    grid: SnakeGrid,
    world: SnakeWorld,
    rngs: Vec<ChaCha8Rng>,
    sensors: Vec<CurvatureSensor>,
    states: Vec<StateId>,
    stats: MdpStats,
}

impl MultiSnakeMdp {
    /// `n` snakes on the config's layout (a seeded map or a map file).
    pub fn new(cfg: SimConfig, seed: u64, n: usize) -> Result<Self, ConfigError> {
        cfg.validate()?;
        let terrain = Arc::new(Terrain::from_config(&cfg.terrain)?);
        Self::with_terrains(cfg, seed, vec![terrain; n])
    }

    /// One snake per given terrain layout (all of the config's grid size).
    pub fn with_terrains(
        cfg: SimConfig,
        seed: u64,
        terrains: Vec<Arc<Terrain>>,
    ) -> Result<Self, ConfigError> {
        cfg.validate()?;
        if terrains
            .iter()
            .any(|t| t.nx() != cfg.terrain.nx || t.ny() != cfg.terrain.ny)
        {
            return Err(ConfigError::Invalid(
                "a terrain does not match the config's grid".into(),
            ));
        }
        let task = cfg.task();
        let spec = task.spec();
        let grid = task.grid;
        let mut world = SnakeWorld::new(&cfg);
        let mut rngs = Vec::new();
        let mut sensors = Vec::new();
        let mut states = Vec::new();
        for (k, terrain) in terrains.into_iter().enumerate() {
            let mut rng = ChaCha8Rng::seed_from_u64(stream_seed(seed, k as u64, 0));
            let pose = start_pose(&cfg, terrain.cell_m(), &mut rng);
            states.push(grid.discretise(terrain.cell_m(), pose));
            world.add_snake(terrain, pose);
            rngs.push(rng);
            sensors.push(CurvatureSensor::new(
                cfg.sensor.noise_std_per_m,
                stream_seed(seed, k as u64, 1),
            ));
        }
        Ok(MultiSnakeMdp {
            spec,
            grid,
            world,
            rngs,
            sensors,
            states,
            stats: MdpStats::default(),
        })
    }

    /// The shared environment spec.
    pub fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    /// Each snake's current state.
    pub fn states(&self) -> &[StateId] {
        &self.states
    }

    /// Number of snakes.
    pub fn len(&self) -> usize {
        self.states.len()
    }

    /// Whether there is no snake.
    pub fn is_empty(&self) -> bool {
        self.states.is_empty()
    }

    /// The counters.
    pub fn stats(&self) -> MdpStats {
        self.stats
    }

    /// The physics world.
    pub fn world(&self) -> &SnakeWorld {
        &self.world
    }

    /// The grid geometry.
    pub fn grid(&self) -> SnakeGrid {
        self.grid
    }

    /// Puts snake `k` at rest, straight, at `pose`, and makes the pose's discretised state its
    /// current state (the reference model's sampler places snakes this way).
    pub fn place(&mut self, k: usize, pose: Pose2) {
        self.world.reset_snake(k, pose);
        let cell_m = self.world.terrain(k).cell_m();
        self.states[k] = self.grid.discretise(cell_m, pose);
    }

    /// A noisy curvature reading of snake `k`'s links, 1/m.
    pub fn read_curvature(&mut self, k: usize) -> [f64; N_LINKS] {
        self.sensors[k].read(self.world.snake(k), self.world.physics())
    }

    /// Every snake takes its action (`actions[k]` for snake `k`; missing entries repeat the
    /// last one): it settles into the primitive's opening shape for `settle_s`, holds the
    /// primitive for its duration, and reports its step. The relocation is measured over the
    /// hold; the state reached, over both. An action out of range is clamped to the last
    /// primitive and counted.
    pub fn step(&mut self, actions: &[ActionId]) -> Vec<Step> {
        let cfg = self.world.config().clone();
        let prims = &cfg.mdp.primitives;
        let n_actions = prims.len();
        let mut taken: Vec<(usize, usize)> = Vec::with_capacity(self.len());
        for k in 0..self.len() {
            let mut a = actions.get(k).or(actions.last()).copied().unwrap_or(0) as usize;
            if a >= n_actions {
                tracing::warn!(action = a, n_actions, "snake action out of range; clamped");
                self.stats.bad_actions += 1;
                a = n_actions - 1;
            }
            taken.push((k, a));
        }
        let start_pose = self.world.run_primitives(&taken);
        taken
            .into_iter()
            .zip(start_pose)
            .map(|((k, a), start)| self.finish_step(k, a as ActionId, start, &cfg))
            .collect()
    }

    fn finish_step(&mut self, k: usize, action: ActionId, start: Pose2, cfg: &SimConfig) -> Step {
        let s = self.states[k];
        let snake = self.world.snake(k);
        let pose = snake.pose(self.world.physics());
        let terrain = Arc::clone(self.world.terrain(k));
        let displacement = cfg.mdp.on_cell.displacement(
            (self.grid, terrain.cell_m()),
            start,
            pose,
            snake.touched_wall(),
        );
        let next = self.grid.discretise(terrain.cell_m(), pose);
        let (outcome, saturated) = self.grid.observe(s, next, displacement.turn_rad as f64);
        self.stats.transitions += 1;
        self.stats.saturated += saturated as u64;
        let reward = self.spec.task.reward(next as usize);
        let done = self.spec.task.terminal[next as usize];
        let state_after = if done {
            self.stats.episodes += 1;
            let start = start_pose(cfg, terrain.cell_m(), &mut self.rngs[k]);
            self.world.reset_snake(k, start);
            self.grid.discretise(terrain.cell_m(), start)
        } else {
            next
        };
        self.states[k] = state_after;
        Step {
            transition: Transition {
                state: s,
                action,
                outcome,
                reward: reward as f32,
                displacement: Some(displacement),
            },
            next: state_after,
            done,
        }
    }
}

/// The start pose: the start cell's centre and sector heading, jittered uniformly by up to
/// `start_jitter` half-cells and `start_jitter` half-sectors, on cells `cell_m` wide. The
/// robot bridge's virtual robot starts the same way.
pub fn start_pose(cfg: &SimConfig, cell_m: f64, rng: &mut ChaCha8Rng) -> Pose2 {
    let m = &cfg.mdp;
    let c = cell_m;
    let j = m.start_jitter;
    let mut u = || {
        if j > 0.0 {
            rng.random_range(-j..j)
        } else {
            0.0
        }
    };
    Pose2 {
        x: (m.start_cell[0] as f64 + 0.5 + 0.5 * u()) * c,
        y: (m.start_cell[1] as f64 + 0.5 + 0.5 * u()) * c,
        theta: m.start_heading as f64 * FRAC_PI_2 + FRAC_PI_4 * u(),
    }
}

/// The snake MDP with one snake: `sim-worker --env snake`'s environment.
pub struct SnakeMdp {
    snakes: MultiSnakeMdp,
}

impl SnakeMdp {
    /// One snake on the config's layout; `seed` drives its start jitter and sensor noise.
    pub fn new(cfg: SimConfig, seed: u64) -> Result<Self, ConfigError> {
        Ok(SnakeMdp {
            snakes: MultiSnakeMdp::new(cfg, seed, 1)?,
        })
    }

    /// The underlying one-snake [`MultiSnakeMdp`] (world, counters, sensors).
    pub fn snakes(&mut self) -> &mut MultiSnakeMdp {
        &mut self.snakes
    }
}

impl Environment for SnakeMdp {
    fn spec(&self) -> &EnvSpec {
        self.snakes.spec()
    }

    fn state(&self) -> StateId {
        self.snakes.states()[0]
    }

    fn step(&mut self, action: ActionId) -> Step {
        self.snakes.step(&[action])[0]
    }
}
