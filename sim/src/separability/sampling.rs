//! Collecting relocations on uniform maps: many isolated snakes per world, random sub-cell
//! starts and headings, one random primitive before each measured one.
//!
//! **One sample.** A snake is placed straight and at rest at a uniform position at least
//! [`WALL_MARGIN_M`] from every wall, with a uniform heading in `[0, 2π)`. It holds one
//! uniformly random primitive (so its curvature, pressures and velocity carry the previous
//! action as the learner's data does), then the measured primitive. From the pose at the
//! start of the measured hold to its end it records the body's
//! [`agents::model::Displacement`] `(Δforward, Δlateral, Δθ)` in the start frame, and the RAM
//! outcome `zeta(s, s')` exactly as `MultiSnakeMdp` observes it:
//! `SnakeGrid::observe(discretise(start), discretise(end), Δθ)`. A snake that a wall pushed
//! during either hold ([`crate::snake::Snake::touched_wall`]) is counted and dropped.
//!
//! **Balanced keys.** Samples are keyed by (action, heading sector of the measured start).
//! The sector is known only after the first hold, so the measured action is chosen then:
//! the least-filled action of the snake's sector. The choice depends on the sector and on
//! other snakes, never on the snake's own previous primitive, so within a key the previous
//! primitive keeps its law given the sector. Rounds of fresh worlds run until every key holds
//! exactly the requested number of samples.

use crate::config::SimConfig;
use crate::terrain::{Terrain, TerrainType};
use crate::world::{for_each_world, SnakeWorld};
use agents::envs::snake::{ConfigError, Pose2, HEADING_SECTORS};
use agents::hash::stream_seed;
use agents::model::{OutcomeId, StateId};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::TAU;
use std::sync::Arc;

/// The least distance from a start position to any wall, m: more than the body's half
/// length (0.24 m) plus two holds of the fastest carpet primitive on the default config
/// (2 x 0.42 m). Downhill on the slope goes further: about 1% of its samples touch a wall.
pub const WALL_MARGIN_M: f64 = 1.0;

/// The most snakes in one world: enough to amortise a round, few enough that the last
/// rounds of a key waste little.
const MAX_SNAKES_PER_ROUND: usize = 64;

/// How many samples to take and how.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SamplingPlan {
    /// Samples per (terrain, action, heading sector), at least 2 (a covariance needs two).
    pub samples_per_key: usize,
    /// Seed of every random draw; terrain `i` of the list draws from stream `(seed, i)`.
    pub seed: u64,
    /// Threads; terrain `i` runs on thread `i % threads`, so results do not depend on it.
    pub threads: usize,
}

/// One measured primitive.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RelocationSample {
    /// `(Δforward m, Δlateral m, Δθ rad)` in the start heading's frame (module docs).
    pub relocation: [f64; 3],
    /// The 27-outcome RAM outcome the MDP would report.
    pub outcome: OutcomeId,
    /// Whether `SnakeGrid::observe` saturated the relocation (more than one cell or a half
    /// turn).
    pub saturated: bool,
}

/// Every sample of one terrain, by action and heading sector.
#[derive(Debug, Clone, PartialEq)]
pub struct TerrainSamples {
    /// The terrain of the uniform map.
    pub terrain: TerrainType,
    /// `keys[action][sector]`: the samples of that key.
    pub keys: Vec<[Vec<RelocationSample>; HEADING_SECTORS]>,
    /// Samples dropped because the body touched a wall.
    pub wall_touching: u64,
}

impl TerrainSamples {
    /// The samples of `action`, every sector pooled.
    pub fn pooled(&self, action: usize) -> impl Iterator<Item = &RelocationSample> {
        self.keys[action].iter().flatten()
    }

    /// The even-indexed and the odd-indexed half of every key: two independent samples of
    /// the same terrain, for the noise floor of the measures.
    pub fn split_halves(&self) -> (TerrainSamples, TerrainSamples) {
        let half = |parity: usize| TerrainSamples {
            terrain: self.terrain,
            keys: self
                .keys
                .iter()
                .map(|sectors| {
                    sectors.each_ref().map(|s| {
                        s.iter()
                            .skip(parity)
                            .step_by(2)
                            .copied()
                            .collect::<Vec<_>>()
                    })
                })
                .collect(),
            wall_touching: 0,
        };
        (half(0), half(1))
    }
}

/// Samples every terrain of `terrains` on a uniform map of the config's grid (a terrain may
/// appear twice: the two entries are independent samples). Errors on an invalid config, an
/// arena too small for [`WALL_MARGIN_M`], fewer than 2 samples per key, or a body that
/// touches a wall in more samples than were asked for (the run would never fill its keys).
pub fn sample_terrains(
    cfg: &SimConfig,
    terrains: &[TerrainType],
    plan: &SamplingPlan,
) -> Result<Vec<TerrainSamples>, ConfigError> {
    cfg.validate()?;
    let (w, h) = (
        cfg.terrain.nx as f64 * cfg.terrain.cell_m,
        cfg.terrain.ny as f64 * cfg.terrain.cell_m,
    );
    if w.min(h) <= 2.0 * WALL_MARGIN_M {
        return Err(ConfigError::Invalid(format!(
            "the arena ({w} m x {h} m) leaves no start {WALL_MARGIN_M} m from every wall"
        )));
    }
    if plan.samples_per_key < 2 {
        return Err(ConfigError::Invalid(
            "at least 2 samples per (terrain, action, sector) are needed for a covariance".into(),
        ));
    }
    let mut samplers: Vec<TerrainSampler> = terrains
        .iter()
        .enumerate()
        .map(|(i, &t)| TerrainSampler::new(cfg, t, stream_seed(plan.seed, i as u64, 0)))
        .collect();
    for_each_world(&mut samplers, plan.threads, |s| {
        s.fill(plan.samples_per_key)
    });
    let quota = plan.samples_per_key;
    if let Some(s) = samplers.iter().find(|s| !s.is_full(quota)) {
        return Err(ConfigError::Invalid(format!(
            "{:?}: {} samples touched a wall, more than were asked for; the body travels \
             further in two holds than the {WALL_MARGIN_M} m margin",
            s.samples.terrain, s.samples.wall_touching
        )));
    }
    Ok(samplers.into_iter().map(|s| s.samples).collect())
}

/// The rounds of one terrain.
struct TerrainSampler<'a> {
    cfg: &'a SimConfig,
    terrain: Arc<Terrain>,
    rng: ChaCha8Rng,
    samples: TerrainSamples,
}

impl<'a> TerrainSampler<'a> {
    fn new(cfg: &'a SimConfig, t: TerrainType, seed: u64) -> Self {
        TerrainSampler {
            cfg,
            terrain: Arc::new(Terrain::uniform(&cfg.terrain, t)),
            rng: ChaCha8Rng::seed_from_u64(seed),
            samples: TerrainSamples {
                terrain: t,
                keys: vec![Default::default(); cfg.mdp.primitives.len()],
                wall_touching: 0,
            },
        }
    }

    /// Runs rounds until every key holds `quota` samples, or gives up once more samples
    /// touched a wall than the keys want in all.
    fn fill(&mut self, quota: usize) {
        let wanted = quota * self.samples.keys.len() * HEADING_SECTORS;
        while self.samples.wall_touching <= wanted as u64 {
            let missing = wanted
                - self
                    .samples
                    .keys
                    .iter()
                    .flatten()
                    .map(Vec::len)
                    .sum::<usize>();
            if missing == 0 {
                return;
            }
            self.round(missing.clamp(8, MAX_SNAKES_PER_ROUND), quota);
        }
    }

    /// Whether every key holds `quota` samples.
    fn is_full(&self, quota: usize) -> bool {
        self.samples.keys.iter().flatten().all(|k| k.len() == quota)
    }

    /// One world of `n` fresh snakes: a random primitive, then the measured one.
    fn round(&mut self, n: usize, quota: usize) {
        let prims = &self.cfg.mdp.primitives;
        let (grid, cell_m) = (self.terrain.grid(), self.terrain.cell_m());
        let (w, h) = self.terrain.extent();
        let mut world = SnakeWorld::new(self.cfg);
        let mut previous = Vec::with_capacity(n);
        for _ in 0..n {
            let pose = Pose2 {
                x: self.rng.random_range(WALL_MARGIN_M..w - WALL_MARGIN_M),
                y: self.rng.random_range(WALL_MARGIN_M..h - WALL_MARGIN_M),
                theta: self.rng.random_range(0.0..TAU),
            };
            let k = world.add_snake(Arc::clone(&self.terrain), pose);
            previous.push((k, self.rng.random_range(0..prims.len())));
        }
        world.run_primitives(&previous);
        let mut touched: Vec<bool> = (0..n).map(|k| world.snake(k).touched_wall()).collect();

        let states: Vec<StateId> = (0..n)
            .map(|k| grid.discretise(cell_m, world.snake(k).pose(world.physics())))
            .collect();
        let mut filled: Vec<[usize; HEADING_SECTORS]> = self
            .samples
            .keys
            .iter()
            .map(|sectors| sectors.each_ref().map(Vec::len))
            .collect();
        let measured: Vec<Option<usize>> = states
            .iter()
            .map(|&state| {
                let sector = grid.decode(state).heading;
                let action = (0..filled.len()).min_by_key(|&a| filled[a][sector])?;
                (filled[action][sector] < quota).then(|| {
                    filled[action][sector] += 1;
                    action
                })
            })
            .collect();
        // A snake left without a key (its sector is full) keeps its drive, unrecorded.
        let listed: Vec<(usize, usize)> = measured
            .iter()
            .enumerate()
            .filter_map(|(k, a)| a.map(|a| (k, a)))
            .collect();
        let held_from = world.run_primitives(&listed);
        for (k, t) in touched.iter_mut().enumerate() {
            *t |= world.snake(k).touched_wall();
        }
        for (&(k, action), start) in listed.iter().zip(held_from) {
            if touched[k] {
                self.samples.wall_touching += 1;
                continue;
            }
            let (state, end) = (states[k], world.snake(k).pose(world.physics()));
            let d = start.displacement_to(end, false);
            let next = grid.discretise(cell_m, end);
            let (outcome, saturated) = grid.observe(state, next, d.turn_rad as f64);
            let sector = grid.decode(state).heading;
            self.samples.keys[action][sector].push(RelocationSample {
                relocation: d.components().map(f64::from),
                outcome,
                saturated,
            });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn small_arenas_and_tiny_quotas_are_rejected() {
        let plan = SamplingPlan {
            samples_per_key: 2,
            seed: 0,
            threads: 1,
        };
        let mut cfg = SimConfig::default();
        cfg.terrain.cell_m = 0.25;
        let err = sample_terrains(&cfg, &[TerrainType::Carpet], &plan).unwrap_err();
        assert!(err.to_string().contains("no start"), "{err}");
        let one = SamplingPlan {
            samples_per_key: 1,
            ..plan
        };
        assert!(sample_terrains(&SimConfig::default(), &[TerrainType::Carpet], &one).is_err());
    }

    #[test]
    fn a_body_that_always_reaches_a_wall_is_an_error_not_a_hang() {
        let mut cfg = SimConfig::default();
        cfg.terrain.surfaces.slope.slope_deg = 45.0;
        cfg.mdp.primitives.primitives.truncate(1);
        let plan = SamplingPlan {
            samples_per_key: 2,
            seed: 0,
            threads: 1,
        };
        let err = sample_terrains(&cfg, &[TerrainType::Slope], &plan).unwrap_err();
        assert!(err.to_string().contains("touched a wall"), "{err}");
    }
}
