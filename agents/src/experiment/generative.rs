//! A type learner on the generative model: the same learner fed by
//! [`GridWorld::sample_at`](crate::envs::GridWorld::sample_at) instead of by its own exploration, so no sample is spent
//! travelling. Two allocations of the samples ([`Allocation`]):
//! - **uniform**: every open state in turn, one action at a time (cycling, offset by the
//!   state), so every state gets an equal share as early as it can;
//! - **most ambiguous first**: [`WARM_ROUNDS`] uniform rounds, then always the state whose
//!   type the learner is least sure of (lowest `min(conf_s, 1 - nov_s)`, Eq. N) among those
//!   with fewer than [`AMBIGUOUS_BUDGET`] samples, uniform again once none is left.
//!
//! The samples each needs to reach model precision are what the learner's inference costs
//! when travel is free. They are references, not lower bounds: a cleverer allocation can
//! do better still (`docs/exploration_log.md`).

use crate::envs::{Environment, GridConfig};
use crate::experiment::run::start_grid;
use crate::experiment::{mean_l1_error, settle, RunConfig};
use crate::learners::Learner;
use crate::learners::{AnyLearner, LearnerKind};
use crate::model::RamError;

/// How a generative run picks the next state to sample (module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Allocation {
    /// Every open state in turn.
    Uniform,
    /// The state whose type the learner is least sure of, after [`WARM_ROUNDS`] uniform
    /// rounds; uniform for a learner without types.
    MostAmbiguous,
}

/// Uniform rounds before [`Allocation::MostAmbiguous`] starts choosing: a state's first
/// samples say little, and the types need data from every region to take shape.
pub const WARM_ROUNDS: usize = 2;

/// [`Allocation::MostAmbiguous`] stops choosing a state once it has this many samples (the
/// uniform round-robin still passes by it).
pub const AMBIGUOUS_BUDGET: usize = 12;

/// Evaluations the model error must stay within `epsilon_model` before the run stops: the
/// threshold rule of [`settle`] over a window of this many evaluations.
pub const CONFIRM_EVALUATIONS: usize = 20;

/// What a generative-model run measured.
#[derive(Debug, Clone, PartialEq)]
pub struct GenerativeTrace {
    /// The steps at which the model error was measured.
    pub eval_steps: Vec<usize>,
    /// Mean L1 model error at each evaluation.
    pub model_error: Vec<f64>,
    /// Samples until the model error settles below `epsilon_model` (`None`: censored at
    /// `cfg.steps`).
    pub samples_to_model_precision: Option<usize>,
}

/// Runs `kind` on the grid `grid` from the generative model with `allocation`, updating
/// after every sample as [`crate::experiment::run_grid`] does, until the model error has
/// stayed within `cfg.epsilon_model` for [`CONFIRM_EVALUATIONS`] evaluations or `cfg.steps`
/// samples.
pub fn run_generative(
    kind: LearnerKind,
    grid: GridConfig,
    cfg: &RunConfig,
    allocation: Allocation,
) -> Result<GenerativeTrace, RamError> {
    let (mut env, mut learner) = start_grid(kind, grid, &cfg.params)?;
    let spec = env.spec().clone();
    let states = env.eval_states();
    let n_actions = spec.ram.spec().n_actions;
    let mut trace = GenerativeTrace {
        eval_steps: Vec::new(),
        model_error: Vec::new(),
        samples_to_model_precision: None,
    };
    learner.update();
    let mut within = 0usize;
    let mut samples = vec![0usize; spec.ram.spec().n_states];
    let chooses = allocation == Allocation::MostAmbiguous && learner.type_evidence(0).is_some();
    for step in 1..=cfg.steps {
        let uniform = states[(step - 1) % states.len()];
        let s = if chooses && step > WARM_ROUNDS * states.len() {
            most_ambiguous(&learner, &states, &samples).unwrap_or(uniform)
        } else {
            uniform
        };
        let t = env.sample_at(s, ((samples[s] + s) % n_actions) as u16);
        samples[s] += 1;
        learner.observe(&t, 1.0)?;
        learner.update();
        if step % cfg.eval_every == 0 || step == cfg.steps {
            let error = mean_l1_error(&learner, &spec.ram, env.true_probs(), &states);
            trace.eval_steps.push(step);
            trace.model_error.push(error);
            within = if error <= cfg.epsilon_model {
                within + 1
            } else {
                0
            };
            if within >= CONFIRM_EVALUATIONS {
                break;
            }
        }
    }
    trace.samples_to_model_precision =
        settle(&trace.eval_steps, &trace.model_error, cfg.epsilon_model);
    Ok(trace)
}

/// The state under [`AMBIGUOUS_BUDGET`] samples whose type `learner` is least sure of (fewer
/// samples, then the lower index, break ties); `None` when none is left. `learner` has
/// types (its [`Learner::type_evidence`] is `Some`).
fn most_ambiguous(learner: &AnyLearner, states: &[usize], samples: &[usize]) -> Option<usize> {
    let sureness = |s: usize| {
        learner
            .type_evidence(s)
            .map_or(f64::INFINITY, |e| e.confidence.min(1.0 - e.novelty))
    };
    states
        .iter()
        .copied()
        .filter(|&s| samples[s] < AMBIGUOUS_BUDGET)
        .map(|s| (sureness(s), samples[s], s))
        .min_by(|a, b| a.0.total_cmp(&b.0).then((a.1, a.2).cmp(&(b.1, b.2))))
        .map(|(_, _, s)| s)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::envs::GridWorld;
    use crate::learners::{
        default_known_threshold, ExplorationMode, LearnerParams, OutcomeLikelihood,
    };
    use crate::planning::ValueIteration;

    fn config(steps: usize) -> RunConfig {
        RunConfig {
            steps,
            eval_every: 50,
            epsilon_model: 0.2,
            epsilon_policy: 0.1,
            params: LearnerParams {
                m: default_known_threshold(5),
                n_types: 3,
                seed: 0,
                exploration: ExplorationMode::ModelBonus,
                likelihood: OutcomeLikelihood::Categorical,
                probe: true,
                vi: ValueIteration::default(),
            },
        }
    }

    #[test]
    fn the_generative_model_draws_from_the_true_law_without_moving_the_agent() {
        let mut env = GridWorld::new(GridConfig::default()).unwrap();
        let (s, a) = (env.eval_states()[40], 2usize);
        let start = env.state();
        let mut freq = [0.0; 5];
        let draws = 20_000;
        for _ in 0..draws {
            let t = env.sample_at(s, a as u16);
            assert_eq!((t.state as usize, t.action as usize), (s, a));
            freq[t.outcome as usize] += 1.0 / draws as f64;
        }
        assert_eq!(env.state(), start, "sampling moved the agent");
        let truth = &env.true_probs()[(s * 4 + a) * 5..(s * 4 + a + 1) * 5];
        for (f, p) in freq.iter().zip(truth) {
            assert!((f - p).abs() < 0.015, "{freq:?} against {truth:?}");
        }
    }

    #[test]
    fn a_generative_run_stops_once_precision_is_confirmed() {
        let cfg = config(20_000);
        let t = run_generative(
            LearnerKind::Oracle,
            GridConfig::default(),
            &cfg,
            Allocation::Uniform,
        )
        .unwrap();
        let reached = t
            .samples_to_model_precision
            .expect("the oracle reaches precision");
        // The oracle pools every state of a type: a few samples per state are plenty.
        assert!(reached < 1_500, "oracle needed {reached} samples");
        let tail = &t.model_error[t.model_error.len() - CONFIRM_EVALUATIONS..];
        assert!(tail.iter().all(|&e| e <= cfg.epsilon_model), "{tail:?}");
        assert_eq!(
            *t.eval_steps.last().unwrap(),
            reached + (CONFIRM_EVALUATIONS - 1) * cfg.eval_every,
            "the run went on past its confirmation window"
        );
    }

    #[test]
    fn a_run_too_short_for_precision_is_censored() {
        let t = run_generative(
            LearnerKind::ScRmax,
            GridConfig::default(),
            &config(300),
            Allocation::MostAmbiguous,
        )
        .unwrap();
        assert_eq!(t.samples_to_model_precision, None);
        assert_eq!(t.eval_steps.last(), Some(&300));
    }

    #[test]
    fn only_a_type_learner_is_allocated_by_ambiguity() {
        let run = |kind, allocation| {
            run_generative(kind, GridConfig::default(), &config(1_500), allocation).unwrap()
        };
        // The oracle has no types to be unsure of: both allocations sample alike.
        assert_eq!(
            run(LearnerKind::Oracle, Allocation::Uniform),
            run(LearnerKind::Oracle, Allocation::MostAmbiguous)
        );
        // SC-Rmax leaves the uniform round-robin after the warm-up rounds.
        let (uniform, ambiguous) = (
            run(LearnerKind::ScRmax, Allocation::Uniform),
            run(LearnerKind::ScRmax, Allocation::MostAmbiguous),
        );
        let warm = WARM_ROUNDS
            * GridWorld::new(GridConfig::default())
                .unwrap()
                .eval_states()
                .len();
        let before = uniform
            .eval_steps
            .iter()
            .take_while(|&&s| s <= warm)
            .count();
        assert_eq!(
            uniform.model_error[..before],
            ambiguous.model_error[..before]
        );
        assert_ne!(
            uniform.model_error[before..],
            ambiguous.model_error[before..]
        );
    }
}
