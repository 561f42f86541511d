//! Learning the terrain map on the physics snake MDP: SC-Rmax (told `K` or learning it) acts on its own policy
//! with many snakes in one Rapier world, and the cell map it infers (one latent type per cell,
//! [`agents::model::Sites`]) is scored against the terrain as the samples come in.
//!
//! Two scores per evaluation, both over the cells with at least one terrain relocation (wall
//! contacts do not count):
//! - the adjusted Rand index of the learned cell types against the terrain types;
//! - one-to-one agreement: the share of those cells whose learned type maps to their terrain
//!   under the best one-to-one map from learned types to terrains ([`one_to_one_agreement`]).
//!
//! The separability measurement (`sim --bin separability`) found every pair of terrains
//! separable on the continuous relocation, so the achievable partition is the true one.

use crate::config::{LayoutSource, SimConfig};
use crate::mdp::MultiSnakeMdp;
use crate::reference::{ReferenceModel, ReferenceScore};
use crate::terrain::Terrain;
use agents::clustering::NormalWishart;
use agents::experiment::adjusted_rand_index;
use agents::learners::OutcomeLikelihood;
use agents::learners::{
    AnyLearner, Clusters, ExplorationMode, Learner, LearnerKind, LearnerParams,
};
use agents::model::{ActionId, MomentTable, Moments};
use agents::planning::ValueIteration;
use serde::Serialize;

/// What one run does.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct TypeMapPlan {
    /// Transitions in all (over every snake).
    pub samples: usize,
    /// Snakes in the world, each acting on the learner's greedy policy; the learner updates
    /// after every round of `snakes` transitions.
    pub snakes: usize,
    /// Score the map every this many transitions.
    pub eval_every: usize,
    /// Which learner acts.
    pub learner: SnakeLearner,
    /// Known-ness threshold `m`.
    pub m: f64,
}

/// The learners of the snake benchmarks, all with the same `m`, `gamma` and seeds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum SnakeLearner {
    /// Plain Rmax.
    Rmax,
    /// RAM-Rmax told the true type of every cell (each heading sector its own frame, as
    /// SC-Rmax's laws `T_k(a, f)` are).
    Oracle,
    /// SC-Rmax, told `K` or learning it.
    ScRmax(Clusters),
}

impl SnakeLearner {
    /// The name in reports: `rmax`, `oracle`, `sc_rmax_k4`, `sc_rmax_auto`.
    pub fn name(self) -> String {
        match self {
            SnakeLearner::Rmax => "rmax".into(),
            SnakeLearner::Oracle => "oracle".into(),
            SnakeLearner::ScRmax(Clusters::Fixed(k)) => format!("sc_rmax_k{k}"),
            SnakeLearner::ScRmax(Clusters::Auto) => "sc_rmax_auto".into(),
        }
    }
}

/// The model error and policy gap of a run against a [`ReferenceModel`], at each evaluation.
#[derive(Debug, Clone, Default, Serialize)]
pub struct ReferenceTrace {
    /// `V°(start)`, the reference policy's value on the reference.
    pub reference_value: f64,
    /// `V^rand(start)` of the uniformly random policy on the reference.
    pub random_value: f64,
    /// [`ReferenceScore::model_error`] at each evaluation.
    pub model_error: Vec<f64>,
    /// [`ReferenceScore::policy_gap`] at each evaluation.
    pub policy_gap: Vec<f64>,
}

/// What one run measured.
#[derive(Debug, Clone, Serialize)]
pub struct TypeMapRun {
    /// The layout's name.
    pub layout: String,
    /// [`SnakeLearner::name`].
    pub learner: String,
    /// `gaussian` or `categorical`.
    pub likelihood: &'static str,
    /// The learner's and the snakes' seed.
    pub seed: u64,
    /// Transitions at each evaluation.
    pub eval_samples: Vec<usize>,
    /// Cells scored at each evaluation.
    pub cells_seen: Vec<usize>,
    /// Types the learner uses at each evaluation.
    pub n_types: Vec<usize>,
    /// ARI at each evaluation.
    pub ari: Vec<f64>,
    /// One-to-one agreement at each evaluation.
    pub agreement: Vec<f64>,
    /// Interior cells: those whose eight neighbours (within the grid) share their terrain,
    /// so the body never straddles two terrains there.
    pub interior_cells: usize,
    /// ARI over the seen interior cells at each evaluation.
    pub interior_ari: Vec<f64>,
    /// Transitions until the ARI reaches `0.8` and stays there (`None`: censored).
    pub samples_to_map: Option<usize>,
    /// What the model could do with the final data: the share of seen cells that laws
    /// fitted on the true partition classify as their own terrain, and the log-likelihood
    /// of the data under the true partition and under the learner's, each with its own
    /// fitted laws. A learner whose partition is wrong yet fits better is limited by its
    /// model, not by its search.
    pub true_laws: TrueLawCheck,
    /// Against the reference model, when the run was given one.
    pub reference: Option<ReferenceTrace>,
}

/// The final data scored under laws fitted on a partition ([`TypeMapRun::true_laws`]).
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct TrueLawCheck {
    /// Share of seen cells whose data are most likely under their own terrain's laws.
    pub agreement: f64,
    /// `sum_s sum_a ln N(x_sa | laws of the true partition)`.
    pub log_likelihood: f64,
    /// The same with laws fitted on the learner's partition.
    pub learner_log_likelihood: f64,
}

/// One Gaussian per (label, heading, action), fitted on the seen cells of `labels` (the
/// posterior mode of [`NormalWishart`]); returns every seen cell's log-likelihood under
/// each label.
fn partition_fit(
    moments: &MomentTable,
    prior: &NormalWishart,
    labels: &[u32],
    seen: &[usize],
    (nf, na): (usize, usize),
) -> Vec<Vec<f64>> {
    let n_labels = labels.iter().max().map_or(1, |&m| m as usize + 1);
    let cell_moments = |c: usize, fa: usize| moments.get(c * nf + fa / na, fa % na);
    let mut pooled = vec![Moments::default(); n_labels * nf * na];
    for &c in seen {
        for fa in 0..nf * na {
            pooled[labels[c] as usize * nf * na + fa].add_weighted(cell_moments(c, fa), 1.0);
        }
    }
    let laws: Vec<_> = pooled.iter().map(|m| prior.map_law(m)).collect();
    seen.iter()
        .map(|&c| {
            (0..n_labels)
                .map(|t| {
                    (0..nf * na)
                        .map(|fa| laws[t * nf * na + fa].ln_likelihood(cell_moments(c, fa)))
                        .sum()
                })
                .collect()
        })
        .collect()
}

/// [`TrueLawCheck`] of the learner's cell map `learned` against the terrain `truth`.
fn true_law_check(
    learner: &AnyLearner,
    prior: &NormalWishart,
    (truth, learned): (&[u32], &[u32]),
    seen: &[usize],
) -> TrueLawCheck {
    let moments = learner.counts().moments();
    let shape = (
        learner.spec().n_states / truth.len(),
        learner.spec().n_actions,
    );
    let own = |labels: &[u32], ll: &[Vec<f64>]| -> f64 {
        seen.iter()
            .zip(ll)
            .map(|(&c, l)| l[labels[c] as usize])
            .sum()
    };
    let true_ll = partition_fit(moments, prior, truth, seen, shape);
    let learned_ll = partition_fit(moments, prior, learned, seen, shape);
    let right = seen
        .iter()
        .zip(&true_ll)
        .filter(|(&c, l)| {
            (0..l.len()).max_by(|&a, &b| l[a].total_cmp(&l[b])) == Some(truth[c] as usize)
        })
        .count();
    TrueLawCheck {
        agreement: right as f64 / seen.len().max(1) as f64,
        log_likelihood: own(truth, &true_ll),
        learner_log_likelihood: own(learned, &learned_ll),
    }
}

/// The terrain type of every cell, row-major (`cell = y * nx + x`).
pub fn cell_terrains(terrain: &Terrain) -> Vec<u32> {
    let nx = terrain.nx();
    (0..nx * terrain.ny())
        .map(|c| terrain.type_at(c % nx, c / nx).index() as u32)
        .collect()
}

/// The oracle's type of every state `s = cell * headings + heading`: its cell's terrain, each
/// heading sector its own frame (`terrain * headings + heading`), as SC-Rmax's laws
/// `T_k(a, f)` split them.
pub fn oracle_types(cell_terrains: &[u32], headings: usize) -> Vec<u32> {
    (0..cell_terrains.len() * headings)
        .map(|s| cell_terrains[s / headings] * headings as u32 + (s % headings) as u32)
        .collect()
}

/// The name of a likelihood in reports.
pub fn likelihood_name(l: &OutcomeLikelihood) -> &'static str {
    match l {
        OutcomeLikelihood::Categorical => "categorical",
        OutcomeLikelihood::Gaussian(_) => "gaussian",
    }
}

/// Runs the plan's learner (SC-Rmax with `likelihood`) on the physics MDP of `cfg` and scores
/// its cell map, and its model and policy against `reference` when given.
pub fn run(
    cfg: &SimConfig,
    layout: &str,
    plan: &TypeMapPlan,
    likelihood: OutcomeLikelihood,
    seed: u64,
    reference: Option<&ReferenceModel>,
) -> anyhow::Result<TypeMapRun> {
    let terrain = Terrain::from_config(&cfg.terrain)?;
    let (nx, ny) = (terrain.nx(), terrain.ny());
    let truth = cell_terrains(&terrain);
    let mut mdp = MultiSnakeMdp::new(cfg.clone(), seed, plan.snakes)?;
    let spec = mdp.spec().clone();
    let params = LearnerParams {
        m: plan.m,
        n_types: 1,
        seed,
        exploration: ExplorationMode::default(),
        likelihood,
        probe: true,
        vi: ValueIteration::default(),
    };
    let headings = spec.sites.n_frames();
    let state_types = oracle_types(&truth, headings);
    let (kind, params) = match plan.learner {
        SnakeLearner::Rmax => (LearnerKind::Rmax, params),
        SnakeLearner::Oracle => (LearnerKind::Oracle, params),
        SnakeLearner::ScRmax(clusters) => clusters.sc_rmax(params),
    };
    let mut learner = AnyLearner::new(kind, &spec, &params, Some(&state_types))?;
    learner.update();
    let score = reference.map(|r| ReferenceScore::new(&r.probs, &spec, params.vi, &state_types));
    let mut out = TypeMapRun {
        layout: layout.to_owned(),
        learner: plan.learner.name(),
        likelihood: likelihood_name(&likelihood),
        seed,
        eval_samples: Vec::new(),
        cells_seen: Vec::new(),
        n_types: Vec::new(),
        ari: Vec::new(),
        agreement: Vec::new(),
        interior_cells: 0,
        interior_ari: Vec::new(),
        samples_to_map: None,
        true_laws: TrueLawCheck::default(),
        reference: score.as_ref().map(|s| ReferenceTrace {
            reference_value: s.reference_value(),
            random_value: s.random_value(),
            ..ReferenceTrace::default()
        }),
    };
    let interior: Vec<bool> = (0..nx * ny)
        .map(|c| {
            let (x, y) = ((c % nx) as i64, (c / nx) as i64);
            (-1..=1).all(|dy| {
                (-1..=1).all(|dx| {
                    let (u, v) = (x + dx, y + dy);
                    u < 0
                        || v < 0
                        || u >= nx as i64
                        || v >= ny as i64
                        || truth[v as usize * nx + u as usize] == truth[c]
                })
            })
        })
        .collect();
    out.interior_cells = interior.iter().filter(|&&i| i).count();
    let mut taken = 0;
    let mut next_eval = plan.eval_every;
    while taken < plan.samples {
        let actions: Vec<ActionId> = mdp
            .states()
            .iter()
            .map(|&s| learner.policy()[s as usize])
            .collect();
        for step in mdp.step(&actions) {
            learner.observe(&step.transition, 1.0)?;
        }
        taken += plan.snakes;
        learner.update();
        if taken >= next_eval || taken >= plan.samples {
            next_eval += plan.eval_every;
            let types = learner.types();
            let seen = seen_cells(&learner, nx * ny, headings);
            let learned: Vec<u32> = seen.iter().map(|&c| types[c * headings]).collect();
            let known: Vec<u32> = seen.iter().map(|&c| truth[c]).collect();
            out.eval_samples.push(taken);
            out.cells_seen.push(seen.len());
            out.n_types.push(learner.n_types());
            out.ari.push(adjusted_rand_index(&learned, &known));
            out.agreement.push(one_to_one_agreement(&learned, &known));
            let inner: Vec<usize> = (0..seen.len()).filter(|&i| interior[seen[i]]).collect();
            out.interior_ari.push(adjusted_rand_index(
                &inner.iter().map(|&i| learned[i]).collect::<Vec<_>>(),
                &inner.iter().map(|&i| known[i]).collect::<Vec<_>>(),
            ));
            if let (Some(score), Some(trace)) = (&score, &mut out.reference) {
                trace.model_error.push(score.model_error(&learner));
                trace.policy_gap.push(score.policy_gap(&learner));
            }
        }
    }
    // The check scores with the snake's prior whichever evidence the learner used.
    if let OutcomeLikelihood::Gaussian(prior) = OutcomeLikelihood::snake() {
        let seen = seen_cells(&learner, nx * ny, headings);
        let types = learner.types();
        let learned: Vec<u32> = (0..nx * ny).map(|c| types[c * headings]).collect();
        out.true_laws = true_law_check(&learner, &prior, (&truth, &learned), &seen);
    }
    let below: Vec<f64> = out.ari.iter().map(|a| -a).collect();
    out.samples_to_map = agents::experiment::settle(&out.eval_samples, &below, -0.8);
    Ok(out)
}

/// The cells with at least one terrain relocation (wall contacts do not count). This reads
/// the moments, not the counts that the learners' visited sites use: a cell seen only
/// against the wall has counts but no relocation, and its type is not scored.
fn seen_cells(learner: &AnyLearner, cells: usize, headings: usize) -> Vec<usize> {
    let moments = learner.counts().moments();
    (0..cells)
        .filter(|&c| {
            (c * headings..(c + 1) * headings)
                .any(|s| moments.state(s).iter().any(|m| m.weight > 0.0))
        })
        .collect()
}

/// The share of items whose learned label maps to their true label under the best
/// one-to-one map from learned labels to true labels (labels without a partner count as
/// wrong). Exhaustive over the maps: labels are terrain types, a handful.
pub fn one_to_one_agreement(learned: &[u32], truth: &[u32]) -> f64 {
    if learned.is_empty() {
        return 0.0;
    }
    let n_l = learned.iter().max().map_or(0, |&m| m as usize + 1);
    let n_t = truth.iter().max().map_or(0, |&m| m as usize + 1);
    let mut table = vec![vec![0usize; n_t]; n_l];
    for (&l, &t) in learned.iter().zip(truth) {
        table[l as usize][t as usize] += 1;
    }
    fn best(table: &[Vec<usize>], row: usize, used: &mut Vec<bool>) -> usize {
        if row == table.len() {
            return 0;
        }
        let mut top = best(table, row + 1, used);
        for t in 0..used.len() {
            if !used[t] {
                used[t] = true;
                top = top.max(table[row][t] + best(table, row + 1, used));
                used[t] = false;
            }
        }
        top
    }
    best(&table, 0, &mut vec![false; n_t]) as f64 / learned.len() as f64
}

/// The layouts a type-map run scores: the default seeded map and two more seeds of it, or
/// the config's own layout when it is not seeded.
pub fn layouts(cfg: &SimConfig) -> Vec<(String, SimConfig)> {
    match &cfg.terrain.layout {
        LayoutSource::Seeded { seed, patches } => [*seed, seed + 4, seed + 16]
            .into_iter()
            .map(|s| {
                let mut c = cfg.clone();
                c.terrain.layout = LayoutSource::Seeded {
                    seed: s,
                    patches: *patches,
                };
                (format!("seeded-{s}"), c)
            })
            .collect(),
        _ => vec![("config".to_owned(), cfg.clone())],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn agreement_finds_the_best_one_to_one_map() {
        // Learned labels are a renaming of the truth except one item.
        let truth = [0, 0, 1, 1, 2, 2, 3, 3];
        let learned = [2, 2, 0, 0, 1, 1, 3, 1];
        assert!((one_to_one_agreement(&learned, &truth) - 7.0 / 8.0).abs() < 1e-12);
        // Two true types merged into one learned type: at most one of them maps.
        let merged = [0, 0, 0, 0, 1, 1, 2, 2];
        assert!((one_to_one_agreement(&merged, &truth) - 6.0 / 8.0).abs() < 1e-12);
    }
}
