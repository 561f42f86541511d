//! How each terrain moves the body under each primitive: the mean relocation, its spread,
//! and how often the RAM outcome reads "stay" (issue 13, item 5: every primitive should move
//! the body a meaningful fraction of a cell).

use super::sampling::{RelocationSample, TerrainSamples};
use crate::terrain::TerrainType;
use agents::envs::snake::{MotionPrimitive, Relocation};
use serde::Serialize;

/// How one terrain moves the body under one primitive.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ActionMotion {
    /// The primitive.
    pub primitive: MotionPrimitive,
    /// Samples, every sector pooled.
    pub samples: usize,
    /// Mean `(Δforward m, Δlateral m, Δθ rad)`.
    pub mean: [f64; 3],
    /// Standard deviation of each component (`n − 1` normalised).
    pub std: [f64; 3],
    /// The mean per heading sector of the start.
    pub sector_means: Vec<[f64; 3]>,
    /// Fraction of samples whose outcome is "stay": same cell, same sector.
    pub stay_fraction: f64,
    /// Fraction of samples the RAM had to saturate (more than a cell, or a half turn).
    pub saturated_fraction: f64,
}

/// One terrain's motion.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TerrainMotion {
    /// The terrain.
    pub terrain: TerrainType,
    /// Samples dropped because the body touched a wall.
    pub wall_touching_excluded: u64,
    /// Per action.
    pub actions: Vec<ActionMotion>,
}

impl TerrainMotion {
    /// The motion of every primitive of `prims` (the action set the samples were taken with).
    pub fn of(s: &TerrainSamples, prims: &[MotionPrimitive]) -> Self {
        TerrainMotion {
            terrain: s.terrain,
            wall_touching_excluded: s.wall_touching,
            actions: prims
                .iter()
                .enumerate()
                .map(|(a, &p)| ActionMotion::of(s, a, p))
                .collect(),
        }
    }
}

impl ActionMotion {
    /// The statistics of `action`'s samples: `mean = Σ x / n`, `std = √(Σ (x − mean)² / (n − 1))`
    /// per component, and the fractions of outcomes that are "stay" (relocation (0, 0, 0)) or
    /// saturated.
    pub fn of(s: &TerrainSamples, action: usize, primitive: MotionPrimitive) -> Self {
        let stay = Relocation {
            forward: 0,
            lateral: 0,
            turn: 0,
        }
        .index();
        let all: Vec<&RelocationSample> = s.pooled(action).collect();
        let n = all.len() as f64;
        let mean_of = |xs: &[&RelocationSample]| {
            let m = xs.len().max(1) as f64;
            std::array::from_fn(|c| xs.iter().map(|x| x.relocation[c]).sum::<f64>() / m)
        };
        let mean: [f64; 3] = mean_of(&all);
        let std = std::array::from_fn(|c| {
            let ss: f64 = all
                .iter()
                .map(|x| (x.relocation[c] - mean[c]).powi(2))
                .sum();
            (ss / (n - 1.0).max(1.0)).sqrt()
        });
        let fraction =
            |f: &dyn Fn(&RelocationSample) -> bool| all.iter().filter(|x| f(x)).count() as f64 / n;
        ActionMotion {
            primitive,
            samples: all.len(),
            mean,
            std,
            sector_means: s.keys[action]
                .iter()
                .map(|k| mean_of(&k.iter().collect::<Vec<_>>()))
                .collect(),
            stay_fraction: fraction(&|x| x.outcome == stay),
            saturated_fraction: fraction(&|x| x.saturated),
        }
    }
}
