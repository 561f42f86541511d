//! Behaviour of the three learners and the planner, on small hand-made and planted models.

mod common;

use common::short_run;

use agents::envs::Environment;
use agents::envs::PlantedModel;
use agents::envs::{GridConfig, GridWorld};
use agents::experiment::adjusted_rand_index;
use agents::learners::ExplorationMode;
use agents::learners::Learner;
use agents::learners::OutcomeLikelihood;
use agents::learners::Rmax;
use agents::learners::{AnyLearner, LearnerKind, LearnerParams};
use agents::learners::{ScRmax, ScRmaxConfig};
use agents::model::{EnvSpec, Ram, RamSpec, Task, Transition};
use agents::planning::{Backup, Optimism, ValueIteration};

/// A 3-state chain 0 -> 1 -> 2 (terminal goal, reward 1). Action 0 "go": outcome 1 moves on;
/// action 1 "wait": outcome 0 stays.
fn chain(gamma: f64) -> EnvSpec {
    let spec = RamSpec::new(3, 2, 2);
    let ram = Ram::new(spec, vec![0, 1, 1, 2, 2, 2]).unwrap();
    let task = Task {
        on_enter: vec![0.0, 0.0, 1.0],
        step: 0.0,
        terminal: vec![false, false, true],
        start: 0,
        gamma,
    };
    EnvSpec::new("chain", ram, task).unwrap()
}

#[test]
fn value_iteration_matches_the_hand_solved_chain() {
    // "go" succeeds with p = 0.8, else stays. V(1) = p / (1 - (1-p) gamma); V(0) = p gamma V(1) / (1 - (1-p) gamma).
    let (p, gamma) = (0.8, 0.9);
    let env = chain(gamma);
    let backup = Backup::new(&env.ram, &env.task);
    // probs[s][a][o]: go = (1-p, p), wait = (1, 0).
    let row = [1.0 - p, p, 1.0, 0.0];
    let probs: Vec<f64> = (0..3).flat_map(|_| row).collect();
    let mut v = vec![0.0; 3];
    let mut pi = vec![1; 3];
    let stats = backup.solve(
        &ValueIteration {
            tolerance: 1e-12,
            max_sweeps: 10_000,
        },
        &probs,
        Optimism::NONE,
        &mut v,
        &mut pi,
    );
    let v1 = p / (1.0 - (1.0 - p) * gamma);
    let v0 = p * gamma * v1 / (1.0 - (1.0 - p) * gamma);
    assert!((v[1] - v1).abs() < 1e-9, "V(1) = {} want {v1}", v[1]);
    assert!((v[0] - v0).abs() < 1e-9, "V(0) = {} want {v0}", v[0]);
    assert_eq!(v[2], 0.0);
    assert_eq!(&pi[..2], &[0, 0]);
    assert!(stats.residual < 1e-12);
}

#[test]
fn unknown_pairs_get_the_rmax_value() {
    let env = chain(0.9);
    let backup = Backup::new(&env.ram, &env.task);
    let probs = vec![0.5; 12];
    let known = vec![0.0; 6];
    let mut v = vec![0.0; 3];
    let mut pi = vec![0; 3];
    backup.solve(
        &ValueIteration::default(),
        &probs,
        Optimism::rmax(&known),
        &mut v,
        &mut pi,
    );
    assert!((v[0] - 1.0 / (1.0 - 0.9)).abs() < 1e-9);
}

#[test]
fn a_bonus_is_a_per_step_reward_backed_up_on_the_model() {
    // "wait" (action 1) stays at 0 forever with bonus b: its value is b / (1 - gamma), which
    // beats going for the goal (worth at most 1) once b > 1 - gamma.
    let (gamma, b) = (0.9, 0.5);
    let env = chain(gamma);
    let backup = Backup::new(&env.ram, &env.task);
    let row = [0.2, 0.8, 1.0, 0.0];
    let probs: Vec<f64> = (0..3).flat_map(|_| row).collect();
    let mut bonus = vec![0.0; 6];
    bonus[1] = b;
    let (mut v, mut pi) = (vec![0.0; 3], vec![0; 3]);
    let vi = ValueIteration {
        tolerance: 1e-12,
        max_sweeps: 10_000,
    };
    backup.solve(&vi, &probs, Optimism::bonus(&bonus), &mut v, &mut pi);
    assert!((v[0] - b / (1.0 - gamma)).abs() < 1e-9, "V(0) = {}", v[0]);
    assert_eq!(pi[0], 1);
    // Without the bonus the same model goes for the goal.
    backup.solve(&vi, &probs, Optimism::NONE, &mut v, &mut pi);
    assert_eq!(pi[0], 0);
    assert!(v[0] < 1.0);
}

#[test]
fn rmax_marks_a_pair_known_exactly_at_m() {
    let env = chain(0.9);
    let m = 5.0;
    let mut rmax = Rmax::new(&env, m, ValueIteration::default());
    let t = Transition {
        state: 0,
        action: 0,
        outcome: 1,
        reward: 0.0,
        displacement: None,
    };
    for i in 1..=6 {
        rmax.observe(&t, 1.0).unwrap();
        rmax.update();
        assert_eq!(rmax.is_known(0, 0), i as f64 >= m, "after {i} visits");
        assert_eq!(rmax.knownness()[0], if i as f64 >= m { 0.5 } else { 0.0 });
    }
    assert!(!rmax.is_known(0, 1));
}

#[test]
fn em_recovers_planted_types() {
    // 3 planted types on the 16x16 grid structure, in blocks of 16 states; 40 samples a state.
    let grid = GridWorld::new(GridConfig::default()).unwrap();
    let planted = PlantedModel::plant(grid.spec().clone(), 3, 16, 1);
    let counts = planted.sample_counts(40, 2).unwrap();
    let mut sc = ScRmax::new(&planted.env, ScRmaxConfig::new(3, 46.0, 3)).unwrap();
    sc.replace_counts(counts).unwrap();
    sc.fit(1.0, 500, 1e-9);
    sc.restart();
    let ari = adjusted_rand_index(&sc.types(), &planted.types);
    // Bound: 0.95. Well-separated types and 40 samples a state leave almost no state ambiguous.
    assert!(ari > 0.95, "ARI {ari}");
}

#[test]
fn bad_input_is_a_typed_error_and_touches_nothing() {
    let grid = GridWorld::new(GridConfig::default()).unwrap();
    let params = LearnerParams {
        m: 10.0,
        n_types: 3,
        seed: 0,
        exploration: ExplorationMode::default(),
        likelihood: OutcomeLikelihood::Categorical,
        probe: true,
        vi: ValueIteration::default(),
    };
    for kind in LearnerKind::ALL {
        let mut l = AnyLearner::new(kind, grid.spec(), &params, Some(grid.true_types())).unwrap();
        let good = Transition {
            state: 3,
            action: 1,
            outcome: 2,
            reward: 0.0,
            displacement: None,
        };
        l.observe(&good, 1.0).unwrap();
        let before = l.counts().clone();
        let bad = [
            Transition { state: 256, ..good },
            Transition { action: 4, ..good },
            Transition { outcome: 5, ..good },
            Transition {
                reward: f32::NAN,
                ..good
            },
            Transition {
                reward: f32::INFINITY,
                ..good
            },
        ];
        for t in bad {
            assert!(l.observe(&t, 1.0).is_err(), "{kind:?} accepted {t:?}");
        }
        assert!(l.observe(&good, f64::NAN).is_err());
        assert!(l.observe(&good, -1.0).is_err());
        let wrong = agents::model::CountTable::new(RamSpec::new(10, 4, 5));
        assert!(matches!(
            l.observe_counts(&wrong, 1.0),
            Err(agents::model::RamError::ShapeMismatch { .. })
        ));
        assert!(l.replace_counts(wrong).is_err());
        assert_eq!(l.counts(), &before, "{kind:?} was touched by bad input");
    }
    assert!(AnyLearner::new(LearnerKind::Oracle, grid.spec(), &params, None).is_err());
    assert!(AnyLearner::new(LearnerKind::Oracle, grid.spec(), &params, Some(&[0, 1])).is_err());
}

#[test]
fn every_learner_is_deterministic_for_a_seed() {
    for kind in LearnerKind::ALL {
        let a = short_run(kind, 4, 3000, ExplorationMode::default());
        let b = short_run(kind, 4, 3000, ExplorationMode::default());
        assert_eq!(a, b, "{kind:?}");
    }
}

#[test]
fn sc_rmax_learns_the_model_faster_than_rmax() {
    // After 8000 samples on seed 0, SC-Rmax's pooled type models are far more precise than
    // Rmax's per-pair counts, and the oracle is at least as good as SC-Rmax.
    let steps = 8000;
    let err = |k| {
        *short_run(k, 0, steps, ExplorationMode::default())
            .model_error
            .last()
            .unwrap()
    };
    let (rmax, sc, oracle) = (
        err(LearnerKind::Rmax),
        err(LearnerKind::ScRmax),
        err(LearnerKind::Oracle),
    );
    assert!(sc < 0.5 * rmax, "sc {sc} rmax {rmax}");
    assert!(oracle <= sc + 0.05, "oracle {oracle} sc {sc}");
}
