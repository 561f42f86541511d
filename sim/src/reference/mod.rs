//! The reference model of the physics snake MDP: `P(o | s, a)` estimated from many physics
//! transitions of every (state, action), because a physics MDP has no closed form. `snake-fig`
//! scores every learner's model and greedy policy against it (issue 13, item 6).
//!
//! **Sampling.** Worlds of [`SNAKES_PER_WORLD`] snakes on the config's own layout, stepped by
//! [`MultiSnakeMdp`], so every transition is observed exactly as a learner observes it. A
//! snake is placed straight and at rest at a uniform pose of a non-terminal state that still
//! lacks samples: uniform in its cell (at least [`WALL_CLEARANCE_M`] from the arena walls)
//! and uniform in its heading sector. It then walks [`ReferencePlan::walk`] primitives, each
//! the least-sampled action of the state it is in (ties at random), and is placed again; an
//! episode's end places it at once. Every transition counts, so after the first step of a walk
//! the body carries the previous primitive's shape, as in a learner's data. World `w` fills its
//! own share `ceil(n / WORLDS)` of every pair from stream `(seed, w)`, so the estimate does not
//! depend on the thread count.
//!
//! **Its own error.** Each pair's samples alternate between two halves. With per-outcome
//! errors roughly independent and Gaussian, a half's estimate is off by `e_{n/2}` in L1, the
//! two halves differ by about `sqrt(2) e_{n/2}`, and the full estimate is off by
//! `e_n = e_{n/2} / sqrt(2)`, so `e_n ~ L1(half_0, half_1) / 2` ([`ReferenceModel::error`]).
//! Both L1 distances are taken on next-state laws (outcomes merged through `eta`), as the
//! model error of [`agents::experiment::mean_l1_error`] is.

mod sampling;
mod score;

pub use sampling::estimate;
pub use score::ReferenceScore;

use crate::config::SimConfig;
use crate::render::write_atomically;
use agents::hash::Fnv1a;
use agents::model::EnvSpec;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Snakes per sampling world.
pub const SNAKES_PER_WORLD: usize = 32;

/// Sampling worlds: each fills `ceil(n / WORLDS)` samples of every pair.
pub const WORLDS: usize = 4;

/// The least distance from a placed snake's centre to an arena wall, m: the straight body's
/// half length (0.24 m on the default config) and a centimetre.
pub const WALL_CLEARANCE_M: f64 = 0.25;

/// The cache file's format: a file of another format is estimated again.
pub(crate) const FORMAT: u32 = 2;

/// How to estimate a reference model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ReferencePlan {
    /// Samples of every non-terminal (state, action), at least 2 (one per half).
    pub samples_per_pair: usize,
    /// Primitives a placed snake walks before it is placed again (at least 1).
    pub walk: usize,
    /// Seed of every draw.
    pub seed: u64,
}

/// `P(o | s, a)` of the physics MDP, estimated by sampling (module docs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReferenceModel {
    /// [`FORMAT`].
    pub format: u32,
    /// Hash of the config and the plan it was estimated for ([`cache_key`]).
    pub key: u64,
    /// The plan.
    pub plan: ReferencePlan,
    /// `P(o | s, a)`, flat in `(s, a, o)` as `RamSpec::sao`; terminal states' rows are uniform
    /// (never used: `V(terminal) = 0`).
    pub probs: Vec<f64>,
    /// Samples of each `(s, a)`, flat in `(s, a)`.
    pub samples: Vec<u32>,
    /// Outcome counts of each half (every other sample of a pair), flat in `(s, a, o)`.
    pub half_counts: [Vec<u32>; 2],
    /// Mean over the non-terminal pairs of the L1 distance between the two halves' laws.
    pub split_half_l1: f64,
    /// Physics transitions taken in all.
    pub transitions: u64,
    /// Wall-clock seconds the estimate took.
    pub seconds: f64,
}

impl ReferenceModel {
    /// The estimate's own mean L1 error, `split_half_l1 / 2` (module docs).
    pub fn error(&self) -> f64 {
        self.split_half_l1 / 2.0
    }

    /// Whether the laws fit `spec`: one row of outcomes per (state, action), each a law
    /// (finite, in `[0, 1]`, summing to 1), and half counts of the same shape.
    pub fn fits(&self, spec: &EnvSpec) -> bool {
        let rs = spec.ram.spec();
        let (pairs, h) = (rs.n_states * rs.n_actions, rs.n_outcomes);
        self.samples.len() == pairs
            && self.probs.len() == pairs * h
            && self.half_counts.iter().all(|c| c.len() == pairs * h)
            && self.probs.chunks(h).all(|row| {
                row.iter().all(|p| (0.0..=1.0).contains(p))
                    && (row.iter().sum::<f64>() - 1.0).abs() < 1e-6
            })
    }

    /// Half `i`'s own `P(o | s, a)`: an independent estimate from half the samples.
    pub fn half_probs(&self, i: usize) -> Vec<f64> {
        let h = self.probs.len() / self.samples.len().max(1);
        self.half_counts[i].chunks(h.max(1)).flat_map(law).collect()
    }
}

/// The empirical law of one pair's outcome counts (uniform when there are none).
pub(crate) fn law(counts: &[u32]) -> Vec<f64> {
    let n: u32 = counts.iter().sum();
    let h = counts.len() as f64;
    counts
        .iter()
        .map(|&c| if n == 0 { 1.0 / h } else { c as f64 / n as f64 })
        .collect()
}

/// The cache key of a config and plan: FNV-1a over the config's JSON, the plan and [`FORMAT`].
pub fn cache_key(cfg: &SimConfig, plan: &ReferencePlan) -> u64 {
    let mut h = Fnv1a::default();
    h.write(&serde_json::to_vec(cfg).unwrap_or_default());
    h.write(&serde_json::to_vec(plan).unwrap_or_default());
    h.write(&FORMAT.to_le_bytes());
    h.finish()
}

/// The cache file of a config and plan in `dir`.
pub fn cache_path(dir: &Path, cfg: &SimConfig, plan: &ReferencePlan) -> PathBuf {
    dir.join(format!("reference-{:016x}.json", cache_key(cfg, plan)))
}

/// The cached reference of `cfg` and `plan` in `dir`, or a fresh estimate written there
/// atomically. A cache file that does not parse, whose key differs, or whose laws do not fit
/// the config's MDP ([`ReferenceModel::fits`]) is estimated again, with a warning.
pub fn load_or_estimate(
    cfg: &SimConfig,
    plan: &ReferencePlan,
    dir: &Path,
    threads: usize,
) -> anyhow::Result<(ReferenceModel, bool)> {
    let path = cache_path(dir, cfg, plan);
    let key = cache_key(cfg, plan);
    if let Ok(bytes) = std::fs::read(&path) {
        match serde_json::from_slice::<ReferenceModel>(&bytes) {
            Ok(r) if r.key == key && r.format == FORMAT && r.fits(&cfg.task().spec()) => {
                return Ok((r, true))
            }
            Ok(_) => {
                tracing::warn!(path = %path.display(), "reference cache is for another config or does not fit its MDP; estimating again")
            }
            Err(e) => {
                tracing::warn!(path = %path.display(), error = %e, "reference cache does not parse; estimating again")
            }
        }
    }
    let r = estimate(cfg, plan, threads)?;
    write_atomically(&path, &serde_json::to_vec(&r)?)?;
    Ok((r, false))
}

/// The non-terminal states: the ones a learner is scored on.
pub fn open_states(spec: &EnvSpec) -> Vec<usize> {
    (0..spec.ram.spec().n_states)
        .filter(|&s| !spec.task.terminal[s])
        .collect()
}
