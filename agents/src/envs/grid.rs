//! The paper's grid benchmark (Fig. 3): a `W x H` grid (16 x 16 by default), 4 actions
//! (N, E, S, W), 5 outcomes (stay, N, E, S, W), terrain types with different slip laid out in
//! contiguous regions, interior walls, a goal with reward 1, and a seed that fixes the layout
//! and the noise.
//!
//! Outcome laws are relative to the action: a type is `(forward, stay, left, right, back)`
//! probabilities, optionally mixed with a drift `g` towards a fixed compass direction (a slope):
//! `T_k(a) = (1 - g) rotate(base_k, a) + g onehot(drift_k)`.

use crate::envs::categorical;
use crate::envs::{Environment, Step};
use crate::model::RamError;
use crate::model::Transition;
use crate::model::{ActionId, Ram, RamSpec, StateId};
use crate::model::{EnvSpec, Task};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Outcome index of "stay".
pub const STAY: usize = 0;
/// Compass moves as `(dx, dy)`, in action order N, E, S, W (outcome = action + 1).
pub const MOVES: [(i32, i32); 4] = [(0, 1), (1, 0), (0, -1), (-1, 0)];

/// A terrain type of the grid: action-relative slip and an optional drift.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GridTerrain {
    /// Name, for plots.
    pub name: &'static str,
    /// `(forward, stay, left, right, back)`; sums to 1.
    pub base: [f64; 5],
    /// Drift weight `g` and its compass direction (0 = N .. 3 = W).
    pub drift: (f64, usize),
}

/// Eight distinguishable terrain types; a grid with `K` types uses the first `K`.
pub const TERRAINS: [GridTerrain; 8] = [
    GridTerrain::new("carpet", [0.85, 0.05, 0.04, 0.04, 0.02], (0.0, 0)),
    GridTerrain::new("sand", [0.40, 0.50, 0.04, 0.04, 0.02], (0.0, 0)),
    GridTerrain::new("ice", [0.50, 0.04, 0.20, 0.20, 0.06], (0.0, 0)),
    GridTerrain::new("slope-south", [0.85, 0.05, 0.04, 0.04, 0.02], (0.35, 2)),
    GridTerrain::new("mud", [0.30, 0.30, 0.05, 0.05, 0.30], (0.0, 0)),
    GridTerrain::new("camber", [0.55, 0.05, 0.35, 0.03, 0.02], (0.0, 0)),
    GridTerrain::new("slope-east", [0.85, 0.05, 0.04, 0.04, 0.02], (0.35, 1)),
    GridTerrain::new("gravel", [0.65, 0.20, 0.06, 0.06, 0.03], (0.0, 0)),
];

impl GridTerrain {
    /// A terrain named `name` with slip law `base` and drift `(g, direction)`.
    pub const fn new(name: &'static str, base: [f64; 5], drift: (f64, usize)) -> Self {
        GridTerrain { name, base, drift }
    }

    /// `T_k(a)` over the 5 outcomes.
    pub fn outcome_law(&self, action: usize) -> [f64; 5] {
        let mut p = [0.0; 5];
        let [fwd, stay, left, right, back] = self.base;
        let (g, d) = self.drift;
        p[STAY] += (1.0 - g) * stay;
        p[1 + action] += (1.0 - g) * fwd;
        p[1 + (action + 3) % 4] += (1.0 - g) * left;
        p[1 + (action + 1) % 4] += (1.0 - g) * right;
        p[1 + (action + 2) % 4] += (1.0 - g) * back;
        p[1 + d] += g;
        p
    }
}

/// Layout parameters of a grid world.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GridConfig {
    /// Cells along x.
    pub width: usize,
    /// Cells along y.
    pub height: usize,
    /// Number of terrain types (1..=8).
    pub n_types: usize,
    /// Voronoi regions per type (each region is contiguous).
    pub regions_per_type: usize,
    /// Interior wall segments.
    pub wall_segments: usize,
    /// Discount factor.
    pub gamma: f64,
    /// Fixes the layout and the noise.
    pub seed: u64,
}

impl Default for GridConfig {
    /// The paper's 16 x 16 grid with 3 types, 2 regions each, 2 wall segments, `gamma = 0.95`.
    fn default() -> Self {
        GridConfig {
            width: 16,
            height: 16,
            n_types: 3,
            regions_per_type: 2,
            wall_segments: 2,
            gamma: 0.95,
            seed: 0,
        }
    }
}

/// The grid benchmark environment.
#[derive(Debug, Clone)]
pub struct GridWorld {
    cfg: GridConfig,
    spec: EnvSpec,
    types: Vec<u32>,
    walls: Vec<bool>,
    true_probs: Vec<f64>,
    state: StateId,
    rng: ChaCha8Rng,
}

impl GridWorld {
    /// Builds the layout from `cfg.seed`. Start is the corner (0, 0), the goal the opposite one.
    pub fn new(cfg: GridConfig) -> Result<Self, RamError> {
        if cfg.width < 2
            || cfg.height < 2
            || !(1..=TERRAINS.len()).contains(&cfg.n_types)
            || cfg.regions_per_type == 0
        {
            return Err(RamError::InvalidModel(format!(
                "grid needs width, height >= 2, 1..=8 types and >= 1 region per type (got {cfg:?})"
            )));
        }
        let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
        let (w, h) = (cfg.width, cfg.height);
        let n = w * h;
        let start = 0usize;
        let goal = n - 1;
        let types = voronoi_types(&cfg, &mut rng);
        let walls = (0..64)
            .map(|_| random_walls(&cfg, &mut rng, start, goal))
            .find(|walls| all_reachable(w, h, walls, start))
            .unwrap_or_else(|| vec![false; n]);
        let mut eta = Vec::with_capacity(n * 5);
        for s in 0..n {
            let (x, y) = ((s % w) as i32, (s / w) as i32);
            eta.push(s as StateId);
            for (dx, dy) in MOVES {
                let (nx, ny) = (x + dx, y + dy);
                let inside = nx >= 0 && ny >= 0 && (nx as usize) < w && (ny as usize) < h;
                let t = if inside {
                    ny as usize * w + nx as usize
                } else {
                    s
                };
                eta.push(if walls[t] { s as StateId } else { t as StateId });
            }
        }
        let ram = Ram::new(RamSpec::new(n, 4, 5), eta)?;
        let mut on_enter = vec![0.0; n];
        on_enter[goal] = 1.0;
        let mut terminal = vec![false; n];
        terminal[goal] = true;
        let task = Task {
            on_enter,
            step: 0.0,
            terminal,
            start: start as StateId,
            gamma: cfg.gamma,
        };
        let spec = EnvSpec::new(
            format!("grid{w}x{h}k{}s{}", cfg.n_types, cfg.seed),
            ram,
            task,
        )?;
        let mut true_probs = Vec::with_capacity(n * 4 * 5);
        for &k in &types {
            for a in 0..4 {
                true_probs.extend_from_slice(&TERRAINS[k as usize].outcome_law(a));
            }
        }
        Ok(GridWorld {
            cfg,
            spec,
            types,
            walls,
            true_probs,
            state: start as StateId,
            rng,
        })
    }

    /// The same layout with its outcome noise drawn from `seed` instead of the layout seed,
    /// so that several instances of one layout (the fleet's sim workers) draw different
    /// outcome streams.
    pub fn with_noise_seed(mut self, seed: u64) -> Self {
        self.rng = ChaCha8Rng::seed_from_u64(seed);
        self
    }

    /// Back to the start state (a new episode).
    pub fn reset(&mut self) {
        self.state = self.spec.task.start;
    }

    /// The layout parameters.
    pub fn config(&self) -> &GridConfig {
        &self.cfg
    }

    /// The true type of every state (what the oracle is given and SC-Rmax must find).
    pub fn true_types(&self) -> &[u32] {
        &self.types
    }

    /// Wall cells (never entered).
    pub fn walls(&self) -> &[bool] {
        &self.walls
    }

    /// The true `P(o | s, a)`, `S x A x H`.
    pub fn true_probs(&self) -> &[f64] {
        &self.true_probs
    }

    /// One transition of action `action` at state `s < S` drawn from the true law, without
    /// moving the agent: the generative model of PAC-RL (Kearns & Singh 1999), which can
    /// sample any state at will. The noise stream is the one [`Environment::step`] draws from.
    pub fn sample_at(&mut self, s: usize, action: ActionId) -> Transition {
        let a = action as usize % 4;
        let row = &self.true_probs[(s * 4 + a) * 5..(s * 4 + a + 1) * 5];
        let outcome = categorical(row, self.rng.random());
        let next = self.spec.ram.eta_unchecked(s, outcome);
        Transition {
            state: s as StateId,
            action: a as ActionId,
            outcome: outcome as u16,
            reward: self.spec.task.reward(next) as f32,
            displacement: None,
        }
    }

    /// The state-action pairs a learner can visit: open, non-terminal cells, every action.
    pub fn eval_states(&self) -> Vec<usize> {
        (0..self.types.len())
            .filter(|&s| !self.walls[s] && !self.spec.task.terminal[s])
            .collect()
    }
}

impl Environment for GridWorld {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn state(&self) -> StateId {
        self.state
    }

    fn step(&mut self, action: ActionId) -> Step {
        let transition = self.sample_at(self.state as usize, action);
        let next = self
            .spec
            .ram
            .eta_unchecked(transition.state as usize, transition.outcome as usize);
        let done = self.spec.task.terminal[next];
        self.state = if done {
            self.spec.task.start
        } else {
            next as StateId
        };
        Step {
            transition,
            next: self.state,
            done,
        }
    }
}

fn voronoi_types(cfg: &GridConfig, rng: &mut ChaCha8Rng) -> Vec<u32> {
    let (w, h) = (cfg.width, cfg.height);
    let centres: Vec<(i64, i64)> = (0..cfg.n_types * cfg.regions_per_type)
        .map(|_| (rng.random_range(0..w) as i64, rng.random_range(0..h) as i64))
        .collect();
    (0..w * h)
        .map(|s| {
            let (x, y) = ((s % w) as i64, (s / w) as i64);
            let nearest = (0..centres.len())
                .min_by_key(|&i| (centres[i].0 - x).abs() + (centres[i].1 - y).abs())
                .unwrap_or(0);
            (nearest % cfg.n_types) as u32
        })
        .collect()
}

fn random_walls(cfg: &GridConfig, rng: &mut ChaCha8Rng, start: usize, goal: usize) -> Vec<bool> {
    let (w, h) = (cfg.width, cfg.height);
    let mut walls = vec![false; w * h];
    for _ in 0..cfg.wall_segments {
        let horizontal: bool = rng.random();
        let len = rng.random_range(w.min(h) / 3..=w.min(h) / 2).max(1);
        let (x0, y0) = (rng.random_range(0..w), rng.random_range(0..h));
        for i in 0..len {
            let (x, y) = if horizontal {
                (x0 + i, y0)
            } else {
                (x0, y0 + i)
            };
            if x < w && y < h && y * w + x != start && y * w + x != goal {
                walls[y * w + x] = true;
            }
        }
    }
    walls
}

fn all_reachable(w: usize, h: usize, walls: &[bool], start: usize) -> bool {
    let mut seen = vec![false; w * h];
    let mut stack = vec![start];
    seen[start] = true;
    while let Some(s) = stack.pop() {
        let (x, y) = ((s % w) as i32, (s / w) as i32);
        for (dx, dy) in MOVES {
            let (nx, ny) = (x + dx, y + dy);
            if nx >= 0 && ny >= 0 && (nx as usize) < w && (ny as usize) < h {
                let t = ny as usize * w + nx as usize;
                if !walls[t] && !seen[t] {
                    seen[t] = true;
                    stack.push(t);
                }
            }
        }
    }
    (0..w * h).all(|s| walls[s] || seen[s])
}
