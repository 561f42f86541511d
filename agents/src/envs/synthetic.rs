//! Planted models for tests and benchmarks: a relocation action model with known types and
//! outcome laws, from which count tables are sampled.
//!
//! [`heading_grid`] is the 2048-state space of the benchmarks: 16 x 16 cells x 8 heading
//! sectors, 9 actions, 27 outcomes `(forward, lateral, turn)` each in `{-1, 0, +1}`, body frame.

use crate::envs::{categorical, standard_normal};
use crate::model::CountTable;
use crate::model::RamError;
use crate::model::Transition;
use crate::model::{EnvSpec, Task};
use crate::model::{Ram, RamSpec, StateId};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A model with planted types: what EM should recover.
#[derive(Debug, Clone)]
pub struct PlantedModel {
    /// The structure and task.
    pub env: EnvSpec,
    /// The true type of every state.
    pub types: Vec<u32>,
    /// `theta_kao`, `K x A x H`.
    pub theta: Vec<f64>,
}

impl PlantedModel {
    /// Plants `n_types` random, well-separated outcome laws on `env`, with types assigned in
    /// contiguous blocks of `block` states. Laws are `softmax(3 z)`, `z ~ N(0, 1)` per entry.
    pub fn plant(env: EnvSpec, n_types: usize, block: usize, seed: u64) -> Self {
        let spec = *env.ram.spec();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut theta = Vec::with_capacity(n_types * spec.n_actions * spec.n_outcomes);
        for _ in 0..n_types * spec.n_actions {
            let row: Vec<f64> = (0..spec.n_outcomes)
                .map(|_| (3.0 * standard_normal(&mut rng)).exp())
                .collect();
            let z: f64 = row.iter().sum();
            theta.extend(row.into_iter().map(|x| x / z));
        }
        let types = (0..spec.n_states)
            .map(|s| ((s / block.max(1)) % n_types) as u32)
            .collect();
        PlantedModel { env, types, theta }
    }

    /// Draws one outcome of `(s, a)`.
    pub fn sample(&self, s: usize, a: usize, rng: &mut impl Rng) -> u16 {
        let spec = self.env.ram.spec();
        let h = spec.n_outcomes;
        let i = (self.types[s] as usize * spec.n_actions + a) * h;
        categorical(&self.theta[i..i + h], rng.random()) as u16
    }

    /// Counts of `per_state` samples in every state, actions drawn uniformly.
    pub fn sample_counts(&self, per_state: usize, seed: u64) -> Result<CountTable, RamError> {
        let spec = *self.env.ram.spec();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut counts = CountTable::new(spec);
        for s in 0..spec.n_states {
            for _ in 0..per_state {
                let a = rng.random_range(0..spec.n_actions);
                let o = self.sample(s, a, &mut rng);
                counts.observe(
                    &Transition {
                        state: s as StateId,
                        action: a as u16,
                        outcome: o,
                        reward: 0.0,
                        displacement: None,
                    },
                    1.0,
                )?;
            }
        }
        Ok(counts)
    }
}

/// The 2048-state heading grid: `width x height` cells x `headings` sectors, 9 actions,
/// 27 body-frame outcomes. A move that leaves the grid keeps the cell but still turns.
/// The goal is the far corner, reward 1, `gamma = 0.95`.
pub fn heading_grid(width: usize, height: usize, headings: usize) -> Result<EnvSpec, RamError> {
    let n = width * height * headings;
    let mut eta = Vec::with_capacity(n * 27);
    for s in 0..n {
        let (cell, h) = (s / headings, s % headings);
        let (x, y) = ((cell % width) as i64, (cell / width) as i64);
        let angle = 2.0 * std::f64::consts::PI * h as f64 / headings as f64;
        let (c, si) = (angle.cos(), angle.sin());
        for o in 0..27 {
            let (f, l, t) = (
                (o / 9) as f64 - 1.0,
                ((o / 3) % 3) as f64 - 1.0,
                (o % 3) as i64 - 1,
            );
            let nx = x + (f * c - l * si).round() as i64;
            let ny = y + (f * si + l * c).round() as i64;
            let inside = nx >= 0 && ny >= 0 && nx < width as i64 && ny < height as i64;
            let (nx, ny) = if inside { (nx, ny) } else { (x, y) };
            let nh = (h as i64 + t).rem_euclid(headings as i64);
            eta.push(((ny * width as i64 + nx) * headings as i64 + nh) as StateId);
        }
    }
    let ram = Ram::new(RamSpec::new(n, 9, 27), eta)?;
    let mut on_enter = vec![0.0; n];
    let mut terminal = vec![false; n];
    for h in 0..headings {
        on_enter[n - headings + h] = 1.0;
        terminal[n - headings + h] = true;
    }
    EnvSpec::new(
        format!("heading-grid{width}x{height}x{headings}"),
        ram,
        Task {
            on_enter,
            step: 0.0,
            terminal,
            start: 0,
            gamma: 0.95,
        },
    )
}
