//! The snake MDP: the physics seen through a grid, as a relocation action model.
//!
//! **States** `(cell x, cell y, heading sector)`: the cell holding the centre of mass and the
//! nearest of four headings (0 = +x, 1 = +y, 2 = -x, 3 = -y) to the tail-to-head chord.
//! `s = (y * nx + x) * 4 + h`.
//!
//! **Actions**: the motion primitives of `agents::gait` (`PrimitiveSet::standard()`: nine
//! `(A, phi)` pairs), each held for its duration with Eq. 1's clock restarted.
//!
//! **Outcomes**: the relocation in the body frame of the starting heading, `forward`,
//! `lateral` (to the left) and `turn` (counter-clockwise sectors), each in `{-1, 0, +1}`:
//! 27 outcomes, `o = 9 (forward + 1) + 3 (lateral + 1) + (turn + 1)`. Why four sectors and
//! one-cell steps: with headings on the grid axes, a body-frame step of at most one cell is
//! exactly one of the nine neighbouring cells, so `eta` maps the 27 outcomes one-to-one onto
//! the neighbouring (cell, heading) states and the observed outcome is `zeta(s, s')` with no
//! rounding of its own. Eight sectors would make diagonal headings' body-frame steps land
//! between cells. The cell size (0.5 m) is set so that the fastest primitive moves the body
//! about one cell per hold; a larger relocation is saturated to one cell (and a half turn to
//! one sector, in the direction the body actually turned) and counted in
//! [`MdpStats::saturated`]: then `eta(s, o)` is the nearest representable state, while the
//! reported next state is always the true discretised pose.
//!
//! **eta** applies an outcome to a state and clamps at the walls; the physical arena has
//! walls at the grid edge too (see `Terrain::wall_force`), so a snake at a wall observes the
//! same clamped relocation. **Rewards**: entering a goal cell (terminal) or a hazard cell,
//! plus a step cost. The terrain types stay hidden; the spec depends only on the grid and
//! the task, so every layout of one grid shares one environment-spec hash.

use crate::config::{ConfigError, SimConfig};
use crate::sensors::CurvatureSensor;
use crate::snake::{Drive, Pose2};
use crate::terrain::Terrain;
use crate::world::SnakeWorld;
use agents::gait::N_LINKS;
use agents::Transition;
use agents::{ActionId, EnvSpec, Environment, OutcomeId, Ram, RamSpec, StateId, Step, Task};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI, TAU};
use std::sync::Arc;

/// Number of heading sectors.
pub const HEADING_SECTORS: usize = 4;
/// Number of outcomes: 3 forward x 3 lateral x 3 turn.
pub const N_OUTCOMES: usize = 27;

/// The unit grid step of each heading sector.
const SECTOR_DIR: [(i64, i64); HEADING_SECTORS] = [(1, 0), (0, 1), (-1, 0), (0, -1)];

/// A relocation in the body frame: each component in `{-1, 0, +1}`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Relocation {
    /// Cells along the heading.
    pub forward: i8,
    /// Cells to the left of the heading.
    pub lateral: i8,
    /// Heading sectors counter-clockwise.
    pub turn: i8,
}

impl Relocation {
    /// The outcome index `9 (f + 1) + 3 (l + 1) + (t + 1)`.
    pub fn index(self) -> OutcomeId {
        (9 * (self.forward + 1) + 3 * (self.lateral + 1) + (self.turn + 1)) as OutcomeId
    }

    /// The relocation of an outcome index (`o < 27`).
    pub fn from_index(o: OutcomeId) -> Self {
        let o = o as i8;
        Relocation {
            forward: o / 9 - 1,
            lateral: (o / 3) % 3 - 1,
            turn: o % 3 - 1,
        }
    }
}

/// A decoded state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CellState {
    /// Cell column.
    pub x: usize,
    /// Cell row.
    pub y: usize,
    /// Heading sector.
    pub heading: usize,
}

/// The grid geometry of the MDP: encodes states and applies outcomes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SnakeGrid {
    /// Cells along x.
    pub nx: usize,
    /// Cells along y.
    pub ny: usize,
}

impl SnakeGrid {
    /// Number of states `nx * ny * 4`.
    pub fn n_states(&self) -> usize {
        self.nx * self.ny * HEADING_SECTORS
    }

    /// The state index of a cell and heading.
    pub fn encode(&self, c: CellState) -> StateId {
        ((c.y * self.nx + c.x) * HEADING_SECTORS + c.heading) as StateId
    }

    /// The cell and heading of a state index.
    pub fn decode(&self, s: StateId) -> CellState {
        let s = s as usize;
        let cell = s / HEADING_SECTORS;
        CellState {
            x: cell % self.nx,
            y: cell / self.nx,
            heading: s % HEADING_SECTORS,
        }
    }

    /// `eta(s, o)`: the body-frame relocation applied on the grid, clamped at the walls.
    pub fn eta(&self, s: StateId, o: OutcomeId) -> StateId {
        let c = self.decode(s);
        let r = Relocation::from_index(o);
        let (fx, fy) = SECTOR_DIR[c.heading];
        let (lx, ly) = SECTOR_DIR[(c.heading + 1) % HEADING_SECTORS];
        let x = c.x as i64 + r.forward as i64 * fx + r.lateral as i64 * lx;
        let y = c.y as i64 + r.forward as i64 * fy + r.lateral as i64 * ly;
        self.encode(CellState {
            x: x.clamp(0, self.nx as i64 - 1) as usize,
            y: y.clamp(0, self.ny as i64 - 1) as usize,
            heading: (c.heading as i64 + r.turn as i64).rem_euclid(HEADING_SECTORS as i64) as usize,
        })
    }

    /// The observed outcome of moving from `s` to `next` while the heading turned by
    /// `turned` rad, and whether it had to be saturated to one cell or one sector.
    pub fn observe(&self, s: StateId, next: StateId, turned: f64) -> (OutcomeId, bool) {
        let (a, b) = (self.decode(s), self.decode(next));
        let dx = b.x as i64 - a.x as i64;
        let dy = b.y as i64 - a.y as i64;
        let (sx, sy) = (dx.clamp(-1, 1), dy.clamp(-1, 1));
        let (fx, fy) = SECTOR_DIR[a.heading];
        let (lx, ly) = SECTOR_DIR[(a.heading + 1) % HEADING_SECTORS];
        let dh = (b.heading as i64 - a.heading as i64).rem_euclid(HEADING_SECTORS as i64);
        let turn = match dh {
            0 => 0,
            1 => 1,
            3 => -1,
            _ => {
                if turned >= 0.0 {
                    1
                } else {
                    -1
                }
            }
        };
        let r = Relocation {
            forward: (sx * fx + sy * fy) as i8,
            lateral: (sx * lx + sy * ly) as i8,
            turn,
        };
        (r.index(), sx != dx || sy != dy || dh == 2)
    }

    /// The relocation action model: `eta` for every state and outcome.
    pub fn ram(&self, n_actions: usize) -> Ram {
        let spec = RamSpec {
            n_states: self.n_states(),
            n_actions,
            n_outcomes: N_OUTCOMES,
        };
        let eta = (0..self.n_states() as StateId)
            .flat_map(|s| (0..N_OUTCOMES as OutcomeId).map(move |o| (s, o)))
            .map(|(s, o)| self.eta(s, o))
            .collect();
        Ram::new(spec, eta).expect("the snake grid's eta is well formed")
    }
}

/// The discretised state of a pose.
pub fn discretise(grid: &SnakeGrid, terrain: &Terrain, pose: Pose2) -> StateId {
    let (x, y) = terrain.cell_of(pose.x, pose.y);
    let sector = (pose.theta / FRAC_PI_2)
        .round()
        .rem_euclid(HEADING_SECTORS as f64) as usize;
    grid.encode(CellState {
        x,
        y,
        heading: sector % HEADING_SECTORS,
    })
}

/// The environment spec of the snake MDP for a config: name, `eta` and task.
pub fn snake_spec(cfg: &SimConfig) -> EnvSpec {
    let grid = SnakeGrid {
        nx: cfg.terrain.nx,
        ny: cfg.terrain.ny,
    };
    let m = &cfg.mdp;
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
        .expect("a validated config gives a valid task")
}

/// Counters of a batch.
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
pub struct SnakeBatch {
    spec: EnvSpec,
    grid: SnakeGrid,
    world: SnakeWorld,
    rngs: Vec<ChaCha8Rng>,
    sensors: Vec<CurvatureSensor>,
    states: Vec<StateId>,
    stats: MdpStats,
}

impl SnakeBatch {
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
        let spec = snake_spec(&cfg);
        let grid = SnakeGrid {
            nx: cfg.terrain.nx,
            ny: cfg.terrain.ny,
        };
        let mut world = SnakeWorld::new(&cfg);
        let mut rngs = Vec::new();
        let mut sensors = Vec::new();
        let mut states = Vec::new();
        for (k, terrain) in terrains.into_iter().enumerate() {
            let mut rng = ChaCha8Rng::seed_from_u64(stream_seed(seed, k as u64, 0));
            let pose = start_pose(&cfg, terrain.cell_m(), &mut rng);
            states.push(discretise(&grid, &terrain, pose));
            world.add_snake(terrain, pose);
            rngs.push(rng);
            sensors.push(CurvatureSensor::new(
                cfg.sensor.noise_std_per_m,
                stream_seed(seed, k as u64, 1),
            ));
        }
        Ok(SnakeBatch {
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

    /// Whether the batch has no snake.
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

    /// A noisy curvature reading of snake `k`'s links, 1/m.
    pub fn read_curvature(&mut self, k: usize) -> [f64; N_LINKS] {
        self.sensors[k].read(self.world.snake(k), self.world.physics())
    }

    /// Every snake takes its action (`actions[k]` for snake `k`; missing entries repeat the
    /// last one), holds it for the primitive's duration, and reports its step. An action out
    /// of range is clamped to the last primitive and counted.
    pub fn step(&mut self, actions: &[ActionId]) -> Vec<Step> {
        let cfg = self.world.config().clone();
        let prims = &cfg.mdp.primitives;
        let n_actions = prims.len();
        let mut taken = Vec::with_capacity(self.len());
        let mut start_heading = Vec::with_capacity(self.len());
        for k in 0..self.len() {
            let mut a = actions.get(k).or(actions.last()).copied().unwrap_or(0) as usize;
            if a >= n_actions {
                tracing::warn!(action = a, n_actions, "snake action out of range; clamped");
                self.stats.bad_actions += 1;
                a = n_actions - 1;
            }
            self.world.set_drive(
                k,
                Drive::Gait {
                    gait: prims.gait,
                    primitive: prims.primitives[a],
                },
            );
            taken.push(a as ActionId);
            start_heading.push(self.world.snake(k).heading(self.world.physics()));
        }
        self.world.run(cfg.steps_per_primitive());
        (0..self.len())
            .map(|k| self.finish_step(k, taken[k], start_heading[k], &cfg))
            .collect()
    }

    fn finish_step(&mut self, k: usize, action: ActionId, heading0: f64, cfg: &SimConfig) -> Step {
        let s = self.states[k];
        let pose = self.world.snake(k).pose(self.world.physics());
        let terrain = Arc::clone(self.world.terrain(k));
        let next = discretise(&self.grid, &terrain, pose);
        let turned = wrap_angle(pose.theta - heading0);
        let (outcome, saturated) = self.grid.observe(s, next, turned);
        self.stats.transitions += 1;
        self.stats.saturated += saturated as u64;
        let reward = self.spec.task.reward(next as usize);
        let done = self.spec.task.terminal[next as usize];
        let state_after = if done {
            self.stats.episodes += 1;
            let start = start_pose(cfg, terrain.cell_m(), &mut self.rngs[k]);
            self.world.reset_snake(k, start);
            discretise(&self.grid, &terrain, start)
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

/// A seed for stream `stream` of snake `k` (SplitMix64 finaliser over the three inputs).
fn stream_seed(seed: u64, k: u64, stream: u64) -> u64 {
    let mut z =
        seed ^ k.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ stream.wrapping_mul(0xD1B5_4A32_D192_ED03);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

fn wrap_angle(a: f64) -> f64 {
    (a + PI).rem_euclid(TAU) - PI
}

/// The snake MDP with one snake: `sim-worker --env snake`'s environment.
pub struct SnakeMdp {
    batch: SnakeBatch,
}

impl SnakeMdp {
    /// One snake on the config's layout; `seed` drives its start jitter and sensor noise.
    pub fn new(cfg: SimConfig, seed: u64) -> Result<Self, ConfigError> {
        Ok(SnakeMdp {
            batch: SnakeBatch::new(cfg, seed, 1)?,
        })
    }

    /// The underlying one-snake batch (world, counters, sensors).
    pub fn batch(&mut self) -> &mut SnakeBatch {
        &mut self.batch
    }
}

impl Environment for SnakeMdp {
    fn spec(&self) -> &EnvSpec {
        self.batch.spec()
    }

    fn state(&self) -> StateId {
        self.batch.states()[0]
    }

    fn step(&mut self, action: ActionId) -> Step {
        self.batch.step(&[action])[0]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn outcome_index_round_trips() {
        for o in 0..N_OUTCOMES as OutcomeId {
            assert_eq!(Relocation::from_index(o).index(), o);
        }
        let still = Relocation {
            forward: 0,
            lateral: 0,
            turn: 0,
        };
        assert_eq!(still.index(), 13);
    }

    #[test]
    fn eta_moves_in_the_body_frame_and_clamps_at_walls() {
        let g = SnakeGrid { nx: 5, ny: 4 };
        let s = g.encode(CellState {
            x: 2,
            y: 2,
            heading: 1,
        });
        let fwd_left_ccw = Relocation {
            forward: 1,
            lateral: 1,
            turn: 1,
        };
        // Heading +y: forward is +y, left is -x, a ccw turn gives sector 2.
        assert_eq!(
            g.decode(g.eta(s, fwd_left_ccw.index())),
            CellState {
                x: 1,
                y: 3,
                heading: 2
            }
        );
        let corner = g.encode(CellState {
            x: 4,
            y: 3,
            heading: 0,
        });
        let fwd = Relocation {
            forward: 1,
            lateral: 0,
            turn: 0,
        };
        assert_eq!(g.eta(corner, fwd.index()), corner);
    }

    #[test]
    fn observe_inverts_eta_away_from_walls() {
        let g = SnakeGrid { nx: 6, ny: 6 };
        for h in 0..4 {
            let s = g.encode(CellState {
                x: 3,
                y: 2,
                heading: h,
            });
            for o in 0..N_OUTCOMES as OutcomeId {
                let next = g.eta(s, o);
                assert_eq!(g.observe(s, next, 0.0), (o, false), "h {h} o {o}");
            }
        }
    }

    #[test]
    fn long_moves_saturate_and_are_flagged() {
        let g = SnakeGrid { nx: 6, ny: 6 };
        let s = g.encode(CellState {
            x: 1,
            y: 1,
            heading: 0,
        });
        let far = g.encode(CellState {
            x: 3,
            y: 1,
            heading: 2,
        });
        let (o, sat) = g.observe(s, far, -3.0);
        assert!(sat);
        assert_eq!(
            Relocation::from_index(o),
            Relocation {
                forward: 1,
                lateral: 0,
                turn: -1
            }
        );
    }

    #[test]
    fn spec_marks_goals_terminal_and_hazards_negative() {
        let cfg = SimConfig::default();
        let spec = snake_spec(&cfg);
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
        // The hidden layout does not enter the spec.
        let mut other = cfg.clone();
        other.terrain.layout = crate::config::LayoutSource::Seeded {
            seed: 99,
            patches: 3,
        };
        assert_eq!(snake_spec(&other).fingerprint(), spec.fingerprint());
    }
}
