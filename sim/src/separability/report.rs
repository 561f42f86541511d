//! The separability report: per terrain the motion of each primitive, per terrain pair the
//! Chernoff information of each action on the continuous relocation and on the RAM outcome,
//! pooled over heading sectors and per sector, and the samples per state they imply.

use super::chernoff::{
    gaussian_chernoff, gaussian_exponent, histogram_chernoff, histogram_exponent, implied_samples,
    random_action_chernoff, smoothed_histogram, Gaussian3,
};
use super::motion::TerrainMotion;
use super::sampling::{RelocationSample, SamplingPlan, TerrainSamples, WALL_MARGIN_M};
use crate::config::SimConfig;
use crate::terrain::TerrainType;
use agents::envs::snake::{HEADING_SECTORS, N_OUTCOMES};
use serde::Serialize;

/// The error probability the implied sample counts aim at: `δ = 0.05`.
pub const DELTA: f64 = 0.05;

/// The ridge added to every covariance's diagonal, `(1 mm)²` and `(1 mrad)²`: it keeps
/// singular fits finite. It is below every measured spread but the 1–2 mm lateral drift on
/// sand and smooth floor. Adding the same independent noise to both laws can only lower `C`
/// (data processing), so the ridge errs on the side of less separability.
pub const RIDGE: f64 = 1e-6;

/// One number for each of the three measures.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Measures {
    /// On the continuous relocation, full-covariance Gaussian fits.
    pub continuous: f64,
    /// On the continuous relocation, diagonal-covariance Gaussian fits (the paper's Eq. 2–4).
    pub continuous_diagonal: f64,
    /// On the 27-outcome RAM histogram, add-½ smoothed.
    pub categorical: f64,
}

impl Measures {
    fn map(self, f: impl Fn(f64) -> f64) -> Self {
        Measures {
            continuous: f(self.continuous),
            continuous_diagonal: f(self.continuous_diagonal),
            categorical: f(self.categorical),
        }
    }

    fn zip(self, other: Self, f: impl Fn(f64, f64) -> f64) -> Self {
        Measures {
            continuous: f(self.continuous, other.continuous),
            continuous_diagonal: f(self.continuous_diagonal, other.continuous_diagonal),
            categorical: f(self.categorical, other.categorical),
        }
    }
}

/// The separation of two terrains over the whole action set.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    /// `max_a C_a`: the information per sample of the best single action, nats.
    pub best_action: Measures,
    /// `C_random = max_λ −ln((1/A) Σ_a exp(−k_a(λ)))`: per sample of a uniformly random
    /// action, nats (see `chernoff::random_action_chernoff`).
    pub random_action: Measures,
    /// `(1/A) Σ_a C_a`, nats: an upper bound of `random_action`.
    pub mean_over_actions: Measures,
    /// `ln(1/δ) / best_action`: samples per state to tell the pair apart with the best
    /// action (`null` in JSON when infinite).
    pub samples_best_action: Measures,
    /// `ln(1/δ) / random_action`: samples per state with uniformly random actions.
    pub samples_random_action: Measures,
}

impl Summary {
    fn new(best_action: Measures, random_action: Measures, mean_over_actions: Measures) -> Self {
        Summary {
            best_action,
            random_action,
            mean_over_actions,
            samples_best_action: best_action.map(|c| implied_samples(c, DELTA)),
            samples_random_action: random_action.map(|c| implied_samples(c, DELTA)),
        }
    }
}

/// The separation of two terrains in one view (pooled, or one heading sector).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Separation {
    /// `C_a` for each action, nats.
    pub per_action: Vec<Measures>,
    /// Best, random and mean over the actions.
    pub summary: Summary,
}

/// Two terrains against each other.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PairSeparation {
    /// The pair.
    pub terrains: [TerrainType; 2],
    /// Every heading sector pooled: what a heading-independent `T_k(a)` sees.
    pub pooled: Separation,
    /// Per heading sector of the start (0 = +x, 1 = +y, 2 = −x, 3 = −y): what `T_k(a, h)`
    /// sees from a state of that sector.
    pub sectors: Vec<Separation>,
    /// The least of each number over the sectors (the hardest states), and its samples.
    pub worst_sector: Summary,
}

/// The whole benchmark: run parameters, motion, separations and their noise floor.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SeparabilityReport {
    /// Samples per (terrain, action, heading sector).
    pub samples_per_key: usize,
    /// The sampling seed.
    pub seed: u64,
    /// `δ` of the implied sample counts.
    pub delta: f64,
    /// The covariance ridge, SI units squared.
    pub ridge: f64,
    /// Least distance of a start from the walls, m.
    pub wall_margin_m: f64,
    /// Hold of one primitive, s.
    pub hold_s: f64,
    /// Cell side, m.
    pub cell_m: f64,
    /// Per terrain, in the order sampled.
    pub terrains: Vec<TerrainMotion>,
    /// Every pair of sampled terrains `(i, j)`, `i < j`.
    pub pairs: Vec<PairSeparation>,
    /// Each terrain's even-indexed against its odd-indexed samples: what the estimate reads
    /// between two samples of one law, with half the samples (so about twice the bias of a
    /// full-size comparison). A pair near its floor is not separable at this sample size.
    pub noise_floor: Vec<PairSeparation>,
}

impl SeparabilityReport {
    /// The report of samples taken with `plan` on `cfg`.
    pub fn new(cfg: &SimConfig, plan: &SamplingPlan, samples: &[TerrainSamples]) -> Self {
        let prims = &cfg.mdp.primitives.primitives;
        let fits: Vec<TerrainFits> = samples.iter().map(TerrainFits::of).collect();
        let pairs = (0..samples.len())
            .flat_map(|i| (i + 1..samples.len()).map(move |j| (i, j)))
            .map(|(i, j)| pair_separation(&fits[i], &fits[j]))
            .collect();
        let noise_floor = samples
            .iter()
            .map(|s| {
                let (even, odd) = s.split_halves();
                pair_separation(&TerrainFits::of(&even), &TerrainFits::of(&odd))
            })
            .collect();
        SeparabilityReport {
            samples_per_key: plan.samples_per_key,
            seed: plan.seed,
            delta: DELTA,
            ridge: RIDGE,
            wall_margin_m: WALL_MARGIN_M,
            hold_s: cfg.mdp.primitives.duration_s,
            cell_m: cfg.terrain.cell_m,
            terrains: samples
                .iter()
                .map(|s| TerrainMotion::of(s, prims))
                .collect(),
            pairs,
            noise_floor,
        }
    }
}

/// The fitted laws of one (terrain, action) in one view.
struct ActionFit {
    full: Gaussian3,
    diagonal: Gaussian3,
    histogram: Vec<f64>,
}

impl ActionFit {
    fn of<'a>(samples: impl Iterator<Item = &'a RelocationSample>) -> Self {
        let samples: Vec<&RelocationSample> = samples.collect();
        let points: Vec<[f64; 3]> = samples.iter().map(|s| s.relocation).collect();
        let full = Gaussian3::fit(&points, RIDGE);
        ActionFit {
            full,
            diagonal: full.diagonal(),
            histogram: smoothed_histogram(samples.iter().map(|s| s.outcome as usize), N_OUTCOMES),
        }
    }
}

/// Per action: the pooled fit and one per heading sector.
struct TerrainFits {
    terrain: TerrainType,
    pooled: Vec<ActionFit>,
    sectors: Vec<Vec<ActionFit>>,
}

impl TerrainFits {
    fn of(s: &TerrainSamples) -> Self {
        TerrainFits {
            terrain: s.terrain,
            pooled: (0..s.keys.len())
                .map(|a| ActionFit::of(s.pooled(a)))
                .collect(),
            sectors: (0..HEADING_SECTORS)
                .map(|h| s.keys.iter().map(|k| ActionFit::of(k[h].iter())).collect())
                .collect(),
        }
    }
}

fn pair_separation(a: &TerrainFits, b: &TerrainFits) -> PairSeparation {
    let sectors: Vec<Separation> = a
        .sectors
        .iter()
        .zip(&b.sectors)
        .map(|(x, y)| separation(x, y))
        .collect();
    let least = |f: fn(&Summary) -> Measures| {
        sectors
            .iter()
            .map(|s| f(&s.summary))
            .reduce(|x, y| x.zip(y, f64::min))
            .expect("four sectors")
    };
    PairSeparation {
        terrains: [a.terrain, b.terrain],
        pooled: separation(&a.pooled, &b.pooled),
        worst_sector: Summary::new(
            least(|s| s.best_action),
            least(|s| s.random_action),
            least(|s| s.mean_over_actions),
        ),
        sectors,
    }
}

/// `C_a` for every action of one view, and the summary over actions.
fn separation(a: &[ActionFit], b: &[ActionFit]) -> Separation {
    let per_action: Vec<Measures> = a
        .iter()
        .zip(b)
        .map(|(x, y)| Measures {
            continuous: gaussian_chernoff(&x.full, &y.full),
            continuous_diagonal: gaussian_chernoff(&x.diagonal, &y.diagonal),
            categorical: histogram_chernoff(&x.histogram, &y.histogram),
        })
        .collect();
    let n = per_action.len();
    let best = per_action
        .iter()
        .copied()
        .reduce(|x, y| x.zip(y, f64::max))
        .expect("at least one action");
    let mean = per_action
        .iter()
        .copied()
        .reduce(|x, y| x.zip(y, |u, v| u + v))
        .expect("at least one action")
        .map(|s| s / n as f64);
    let random = Measures {
        continuous: random_action_chernoff(n, |i, l| gaussian_exponent(&a[i].full, &b[i].full, l)),
        continuous_diagonal: random_action_chernoff(n, |i, l| {
            gaussian_exponent(&a[i].diagonal, &b[i].diagonal, l)
        }),
        categorical: random_action_chernoff(n, |i, l| {
            histogram_exponent(&a[i].histogram, &b[i].histogram, l)
        }),
    };
    Separation {
        per_action,
        summary: Summary::new(best, random, mean),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use agents::envs::snake::Relocation;

    /// Two actions in every sector: action 0 moves both terrains alike, action 1 moves the
    /// second terrain 10 cm further; half the samples of action 0 read "stay".
    fn samples(terrain: TerrainType, extra: f64) -> TerrainSamples {
        let stay = Relocation {
            forward: 0,
            lateral: 0,
            turn: 0,
        }
        .index();
        let key = |a: usize| -> Vec<RelocationSample> {
            (0..40)
                .map(|i| {
                    let wobble = 0.01 * ((i * 7919) % 13) as f64 / 13.0;
                    RelocationSample {
                        relocation: [0.1 + a as f64 * extra + wobble, wobble / 2.0, -wobble],
                        outcome: if a == 0 && i % 2 == 0 { stay } else { stay + 9 },
                        saturated: false,
                    }
                })
                .collect()
        };
        TerrainSamples {
            terrain,
            keys: (0..2).map(|a| std::array::from_fn(|_| key(a))).collect(),
            wall_touching: 0,
        }
    }

    #[test]
    fn best_random_and_mean_summarise_the_actions() {
        let mut cfg = SimConfig::default();
        cfg.mdp.primitives.primitives.truncate(2);
        let plan = SamplingPlan {
            samples_per_key: 40,
            seed: 0,
            threads: 1,
        };
        let data = [
            samples(TerrainType::Carpet, 0.0),
            samples(TerrainType::Sand, 0.1),
        ];
        let r = SeparabilityReport::new(&cfg, &plan, &data);
        let p = &r.pairs[0].pooled;
        assert!(p.per_action[0].continuous < 1e-9 && p.per_action[0].categorical < 1e-9);
        assert!(p.per_action[1].continuous > 10.0, "{:?}", p.per_action[1]);
        let s = &p.summary;
        assert_eq!(s.best_action.continuous, p.per_action[1].continuous);
        assert!((s.mean_over_actions.continuous - p.per_action[1].continuous / 2.0).abs() < 1e-9);
        // A random action is the uninformative one half the time: C_random ≤ ln 2.
        let random = s.random_action.continuous;
        assert!(random > 0.69 && random < 2f64.ln() + 1e-12, "{s:?}");
        assert!(
            (s.samples_best_action.continuous * s.best_action.continuous - 20f64.ln()).abs() < 1e-9
        );
        let least = r.pairs[0]
            .sectors
            .iter()
            .map(|x| x.summary.best_action.continuous)
            .fold(f64::INFINITY, f64::min);
        assert_eq!(r.pairs[0].worst_sector.best_action.continuous, least);
        let carpet = &r.terrains[0].actions;
        assert_eq!(
            (carpet[0].stay_fraction, carpet[1].stay_fraction),
            (0.5, 0.0)
        );
        assert!((r.terrains[1].actions[1].mean[0] - carpet[1].mean[0] - 0.1).abs() < 1e-12);
    }
}
