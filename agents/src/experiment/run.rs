//! The online learning loop of the paper's Fig. 3, as a pure function: one learner acting in
//! one grid world for a number of steps, measured as it goes.
//!
//! Thresholds are reached when a measure enters its band and stays there for the rest of the
//! run (a momentary lucky dip does not count). A learner that never settles is censored.

use crate::envs::Environment;
use crate::envs::{GridConfig, GridWorld};
use crate::experiment::mean_l1_error;
use crate::learners::Learner;
use crate::learners::{AnyLearner, LearnerKind, LearnerParams};
use crate::model::RamError;
use crate::planning::{Backup, Optimism};
use serde::{Deserialize, Serialize};

/// What to run and how to measure it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RunConfig {
    /// Environment steps (samples).
    pub steps: usize,
    /// Measure model error and policy value every this many steps.
    pub eval_every: usize,
    /// Model precision: mean L1 error of `P(. | s, a)` below this.
    pub epsilon_model: f64,
    /// Policy: `V*(start) - V^pi(start) <= epsilon_policy * V*(start)`.
    pub epsilon_policy: f64,
    /// Learner parameters (the same for every learner).
    pub params: LearnerParams,
}

/// What one run measured.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunTrace {
    /// Which learner.
    pub learner: LearnerKind,
    /// Cumulative reward after each step.
    pub cumulative_reward: Vec<f64>,
    /// The steps at which the measures below were taken.
    pub eval_steps: Vec<usize>,
    /// Mean L1 model error at each evaluation.
    pub model_error: Vec<f64>,
    /// `V*(start) - V^pi(start)` at each evaluation.
    pub policy_gap: Vec<f64>,
    /// `V*(start)`.
    pub optimal_value: f64,
    /// Samples until the model error settles below `epsilon_model` (`None`: censored).
    pub samples_to_model_precision: Option<usize>,
    /// Samples until the policy gap settles below `epsilon_policy V*(start)` (`None`: censored).
    pub samples_to_policy: Option<usize>,
    /// Adjusted Rand index of the learned types against the truth at the end (visited states).
    pub final_type_ari: f64,
    /// The number of types the learner uses at the end ([`Learner::n_types`]).
    pub final_n_types: usize,
    /// Online stability of the clustering between consecutive updates (published policies).
    pub type_stability: TypeStability,
}

/// Adjusted Rand index between the clusterings of consecutive updates, over the states that
/// had data before the earlier one (a state's first samples are not counted as a relabelling).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TypeStability {
    /// The smallest ARI of any two consecutive updates.
    pub min_ari: f64,
    /// The mean ARI over all consecutive pairs.
    pub mean_ari: f64,
    /// Updates whose partition of the already-visited states differs from the previous one.
    pub changed_updates: usize,
}

/// The world of `grid` and a fresh `kind` learner for it, as every grid experiment starts
/// them (the oracle is given the world's true types).
pub(crate) fn start_grid(
    kind: LearnerKind,
    grid: GridConfig,
    params: &LearnerParams,
) -> Result<(GridWorld, AnyLearner), RamError> {
    let env = GridWorld::new(grid)?;
    let learner = AnyLearner::new(kind, env.spec(), params, Some(env.true_types()))?;
    Ok((env, learner))
}

/// Runs `kind` on the grid `grid` for `cfg.steps` steps.
/// `progress` is called with the number of steps done since its last call, at every evaluation.
pub fn run_grid(
    kind: LearnerKind,
    grid: GridConfig,
    cfg: &RunConfig,
    progress: &(dyn Fn(u64) + Sync),
) -> Result<RunTrace, RamError> {
    let (mut env, mut learner) = start_grid(kind, grid, &cfg.params)?;
    let spec = env.spec().clone();
    let backup = Backup::new(&spec.ram, &spec.task);
    let n = spec.ram.spec().n_states;
    let mut v_star = vec![0.0; n];
    let mut pi_star = vec![0; n];
    backup.solve(
        &cfg.params.vi,
        env.true_probs(),
        Optimism::NONE,
        &mut v_star,
        &mut pi_star,
    );
    let start = spec.task.start as usize;
    let optimal_value = v_star[start];
    let states = env.eval_states();

    let mut trace = RunTrace {
        learner: kind,
        cumulative_reward: Vec::with_capacity(cfg.steps),
        eval_steps: Vec::new(),
        model_error: Vec::new(),
        policy_gap: Vec::new(),
        optimal_value,
        samples_to_model_precision: None,
        samples_to_policy: None,
        final_type_ari: 0.0,
        final_n_types: 0,
        type_stability: TypeStability {
            min_ari: 1.0,
            mean_ari: 1.0,
            changed_updates: 0,
        },
    };
    let mut total = 0.0;
    learner.update();
    let mut visited: Vec<usize> = Vec::new();
    let mut seen = vec![false; n];
    let mut previous = learner.types();
    let mut ari_sum = 0.0;
    for step in 1..=cfg.steps {
        let s = env.state() as usize;
        let a = learner.policy()[s];
        let out = env.step(a);
        learner.observe(&out.transition, 1.0)?;
        learner.update();
        let now = learner.types();
        let pick = |t: &[u32]| visited.iter().map(|&s| t[s]).collect::<Vec<u32>>();
        let ari = crate::experiment::adjusted_rand_index(&pick(&previous), &pick(&now));
        let st = &mut trace.type_stability;
        st.min_ari = st.min_ari.min(ari);
        st.changed_updates += usize::from(ari < 1.0);
        ari_sum += ari;
        previous = now;
        if !seen[s] {
            seen[s] = true;
            visited.push(s);
        }
        total += out.transition.reward as f64;
        trace.cumulative_reward.push(total);
        if step % cfg.eval_every == 0 || step == cfg.steps {
            progress((step - trace.eval_steps.last().copied().unwrap_or(0)) as u64);
            trace.eval_steps.push(step);
            trace.model_error.push(mean_l1_error(
                &learner,
                &spec.ram,
                env.true_probs(),
                &states,
            ));
            let v_pi = backup.evaluate(&cfg.params.vi, env.true_probs(), learner.policy());
            trace.policy_gap.push(optimal_value - v_pi[start]);
        }
    }
    trace.samples_to_model_precision =
        settle(&trace.eval_steps, &trace.model_error, cfg.epsilon_model);
    trace.samples_to_policy = settle(
        &trace.eval_steps,
        &trace.policy_gap,
        cfg.epsilon_policy * optimal_value,
    );
    let visited: Vec<usize> = states
        .iter()
        .copied()
        .filter(|&s| (0..spec.ram.spec().n_actions).any(|a| learner.counts().visits(s, a) > 0.0))
        .collect();
    let learned = learner.types();
    let pick = |t: &[u32]| visited.iter().map(|&s| t[s]).collect::<Vec<u32>>();
    trace.final_type_ari =
        crate::experiment::adjusted_rand_index(&pick(&learned), &pick(env.true_types()));
    trace.final_n_types = learner.n_types();
    trace.type_stability.mean_ari = ari_sum / cfg.steps.max(1) as f64;
    Ok(trace)
}

/// The first step after which every value stays at or below `bound`.
pub fn settle(steps: &[usize], values: &[f64], bound: f64) -> Option<usize> {
    let mut first = None;
    for (&step, &v) in steps.iter().zip(values) {
        if v <= bound {
            first.get_or_insert(step);
        } else {
            first = None;
        }
    }
    first
}
