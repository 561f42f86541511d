//! SC-Rmax learning the number of types: the CRP clustering's moves, its invariants, and the
//! learner built on it.

mod common;

use common::{grid_params, grid_run, short_run};

use agents::clustering::{CrpClustering, CrpConfig, UNASSIGNED};
use agents::envs::categorical;
use agents::envs::Environment;
use agents::envs::PlantedModel;
use agents::envs::{GridConfig, GridWorld};
use agents::experiment::adjusted_rand_index;
use agents::learners::ExplorationMode;
use agents::learners::Learner;
use agents::learners::OutcomeLikelihood;
use agents::learners::{AnyLearner, Clusters, LearnerKind, LearnerParams};
use agents::learners::{ScRmaxAuto, ScRmaxAutoConfig};
use agents::model::{CountTable, Displacement, RamSpec, Transition};
use agents::planning::ValueIteration;
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Adds `n` samples of state `s` drawn from `laws` (`A x H`, the state's true type), actions
/// uniform. Each carries a displacement that grows with its outcome, so the types' pooled
/// moments are exercised too (the categorical clustering does not score them).
fn add_samples(counts: &mut CountTable, s: usize, laws: &[f64], n: usize, rng: &mut ChaCha8Rng) {
    let spec = *counts.spec();
    let h = spec.n_outcomes;
    for _ in 0..n {
        let a = rng.random_range(0..spec.n_actions);
        let o = categorical(&laws[a * h..(a + 1) * h], rng.random());
        let t = Transition {
            state: s as u32,
            action: a as u16,
            outcome: o as u16,
            reward: 0.0,
            displacement: Some(Displacement {
                forward_m: 0.1 * o as f32 + 0.01 * rng.random::<f32>(),
                lateral_m: 0.01 * rng.random::<f32>(),
                turn_rad: 0.0,
                wall_contact: false,
                off_cell: false,
            }),
        };
        counts.observe(&t, 1.0).unwrap();
    }
}

/// The laws of grid terrain `k` as `A x H`.
fn terrain(k: usize) -> Vec<f64> {
    (0..4)
        .flat_map(|a| agents::envs::TERRAINS[k].outcome_law(a))
        .collect()
}

fn fit(c: &mut CrpClustering, counts: &CountTable) {
    c.repool(counts);
    for _ in 0..3 {
        c.full_sweep(counts);
        c.merge_pass();
        c.split_pass(counts);
        c.check(counts).unwrap();
    }
    c.full_sweep(counts);
}

const GRID: RamSpec = RamSpec::new(256, 4, 5);

#[test]
fn types_are_born_when_the_truth_grows_and_die_when_it_shrinks() {
    // Phase 1: states 0..100 are carpet, 100..200 sand: two types.
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut counts = CountTable::new(GRID);
    for s in 0..200 {
        add_samples(&mut counts, s, &terrain(s / 100), 30, &mut rng);
    }
    let mut c = CrpClustering::new(GRID, CrpConfig::default());
    fit(&mut c, &counts);
    assert_eq!(c.n_types(), 2, "sizes {:?}", c.sizes());
    // Phase 2: states 200..256 start to be seen, and they are mud: a third type is born.
    // (60 samples each: with 30, one state in 56 can look like sand by chance.)
    for s in 200..256 {
        add_samples(&mut counts, s, &terrain(4), 60, &mut rng);
    }
    c.repool(&counts);
    c.sweep(&counts, &(200..256).collect::<Vec<_>>());
    c.check(&counts).unwrap();
    assert_eq!(c.n_types(), 3, "sizes {:?}", c.sizes());
    // The first mud states, seen before the new type had data, joined sand; the next sweep
    // moves them over.
    c.full_sweep(&counts);
    let mud = c.assignment()[255];
    assert!(
        (200..256).all(|s| c.assignment()[s] == mud),
        "{:?}",
        &c.assignment()[200..256]
    );
    assert!((0..200).all(|s| c.assignment()[s] != mud));
    // Phase 3: the terrain is re-surveyed and everything turns out to be carpet: types die.
    let mut resurvey = CountTable::new(GRID);
    for s in 0..256 {
        add_samples(&mut resurvey, s, &terrain(0), 30, &mut rng);
    }
    fit(&mut c, &resurvey);
    assert_eq!(c.n_types(), 1, "sizes {:?}", c.sizes());
    assert!(c.assignment().iter().all(|&z| z == 0));
}

#[test]
fn a_state_whose_data_contradicts_its_type_is_moved() {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let mut counts = CountTable::new(GRID);
    for s in 0..200 {
        add_samples(&mut counts, s, &terrain(s / 100), 30, &mut rng);
    }
    let mut c = CrpClustering::new(GRID, CrpConfig::default());
    fit(&mut c, &counts);
    let (carpet, sand) = (c.assignment()[0], c.assignment()[150]);
    assert_ne!(carpet, sand);
    assert_eq!(c.assignment()[42], carpet);
    // State 42 turns out to be sand: 150 new sand samples outweigh its 30 carpet ones.
    add_samples(&mut counts, 42, &terrain(1), 150, &mut rng);
    c.repool(&counts);
    assert_eq!(c.sweep(&counts, &[42]), 1);
    assert_eq!(c.assignment()[42], sand);
    c.check(&counts).unwrap();
}

#[test]
fn the_learner_recovers_the_grid_types_and_its_tables_follow_k() {
    // Counts from the 3-type grid's true laws, 40 a state, given whole.
    let grid = GridWorld::new(GridConfig::default()).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut counts = CountTable::new(*grid.spec().ram.spec());
    let states = grid.eval_states();
    for &s in &states {
        let laws = &grid.true_probs()[s * 20..(s + 1) * 20];
        add_samples(&mut counts, s, laws, 40, &mut rng);
    }
    let mut l = ScRmaxAuto::new(grid.spec(), ScRmaxAutoConfig::new(46.0, 3)).unwrap();
    assert_eq!(l.n_types(), 1);
    l.replace_counts(counts).unwrap();
    for _ in 0..100 {
        l.update();
    }
    assert_eq!(l.n_types(), 3);
    let pick = |t: &[u32]| states.iter().map(|&s| t[s]).collect::<Vec<u32>>();
    let ari = adjusted_rand_index(&pick(&l.types()), &pick(grid.true_types()));
    assert!(ari > 0.95, "ARI {ari}");
    assert!(l.types().iter().all(|&k| (k as usize) < l.n_types()));
    // With ~80 samples a type-action pair on each of 3 types, most open states are known.
    let known = l.knownness();
    let share = states.iter().filter(|&&s| known[s] == 1.0).count() as f64 / states.len() as f64;
    assert!(share > 0.9, "known share {share}");
    // Every published law is a distribution.
    let mut p = [0.0; 5];
    for s in 0..256 {
        for a in 0..4 {
            l.outcome_probs(s, a, &mut p);
            assert!((p.iter().sum::<f64>() - 1.0).abs() < 1e-9);
        }
    }
    // The truth shrinks to one type: K follows and every table stays in range.
    let mut one = CountTable::new(*grid.spec().ram.spec());
    for &s in &states {
        add_samples(&mut one, s, &terrain(0), 40, &mut rng);
    }
    l.replace_counts(one).unwrap();
    for _ in 0..100 {
        l.update();
        assert!(l.types().iter().all(|&k| (k as usize) < l.n_types()));
        assert!(l.knownness().iter().all(|&c| (0.0..=1.0).contains(&c)));
        assert!(l.policy().iter().all(|&a| a < 4));
    }
    assert_eq!(l.n_types(), 1);
}

#[test]
fn em_at_the_crps_k_types_thin_data_better_than_the_crps_own_partition() {
    // The 3-type grid with one sample per pair: too few for the CRP's greedy moves to place
    // each state, enough for EM at the K they find (module docs of `sc_rmax_auto`). Means
    // over four draws, since a single draw of so little data is noisy.
    let grid = GridWorld::new(GridConfig::default()).unwrap();
    let states = grid.eval_states();
    let pick = |t: &[u32]| states.iter().map(|&s| t[s]).collect::<Vec<u32>>();
    let truth = pick(grid.true_types());
    let (mut crp, mut em) = (0.0, 0.0);
    for seed in 0..4 {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut counts = CountTable::new(*grid.spec().ram.spec());
        for &s in &states {
            let laws = &grid.true_probs()[s * 20..(s + 1) * 20];
            add_samples(&mut counts, s, laws, 4, &mut rng);
        }
        let mut l = ScRmaxAuto::new(grid.spec(), ScRmaxAutoConfig::new(46.0, 3)).unwrap();
        l.replace_counts(counts).unwrap();
        for _ in 0..300 {
            l.update();
        }
        assert_eq!(l.clustering().n_types(), l.n_types());
        crp += adjusted_rand_index(&pick(l.clustering().assignment()), &truth) / 4.0;
        em += adjusted_rand_index(&pick(&l.types()), &truth) / 4.0;
    }
    assert!(em > crp + 0.1, "mean ARI: EM {em:.3}, CRP {crp:.3}");
}

#[test]
fn on_fixed_data_no_update_of_auto_lowers_the_crps_posterior() {
    // Every move of an update, the EM proposal of one more type included, is kept only when
    // it raises ln p(z | n); with the counts fixed, nothing else changes it.
    let grid = GridWorld::new(GridConfig::default()).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut counts = CountTable::new(*grid.spec().ram.spec());
    for &s in &grid.eval_states() {
        let laws = &grid.true_probs()[s * 20..(s + 1) * 20];
        add_samples(&mut counts, s, laws, 8, &mut rng);
    }
    let mut l = ScRmaxAuto::new(grid.spec(), ScRmaxAutoConfig::new(46.0, 3)).unwrap();
    l.replace_counts(counts.clone()).unwrap();
    l.update();
    let mut last = l.clustering().log_posterior();
    for i in 0..400 {
        l.update();
        let now = l.clustering().log_posterior();
        assert!(now >= last - 1e-6, "update {i}: {last} -> {now}");
        l.clustering().check(&counts).unwrap();
        last = now;
    }
}

#[test]
fn auto_refuses_a_crp_prior_that_disagrees_with_its_likelihood() {
    let grid = GridWorld::new(GridConfig::default()).unwrap();
    let snake = ScRmaxAutoConfig::new(46.0, 3).with_likelihood(OutcomeLikelihood::snake());
    let mixed = ScRmaxAutoConfig {
        crp: CrpConfig::default(),
        ..snake
    };
    let err = ScRmaxAuto::new(grid.spec(), mixed).unwrap_err().to_string();
    assert!(err.contains("must agree"), "{err}");
    assert!(ScRmaxAuto::new(grid.spec(), ScRmaxAutoConfig::new(46.0, 3)).is_ok());
}

#[test]
fn moves_never_lower_the_posterior() {
    let grid = GridWorld::new(GridConfig::default()).unwrap();
    let planted = PlantedModel::plant(grid.spec().clone(), 4, 16, 5);
    let counts = planted.sample_counts(10, 6).unwrap();
    let mut c = CrpClustering::new(GRID, CrpConfig::default());
    c.repool(&counts);
    c.full_sweep(&counts);
    let mut last = c.log_posterior();
    for _ in 0..4 {
        c.full_sweep(&counts);
        let now = c.log_posterior();
        assert!(now >= last - 1e-6, "sweep {last} -> {now}");
        c.merge_pass();
        let merged = c.log_posterior();
        assert!(merged >= now - 1e-6, "merge {now} -> {merged}");
        c.split_pass(&counts);
        last = c.log_posterior();
        assert!(last >= merged - 1e-6, "split {merged} -> {last}");
    }
}

#[test]
fn auto_is_deterministic_for_a_seed_and_learns_the_model_faster_than_rmax() {
    let a = short_run(LearnerKind::ScRmaxAuto, 4, 8000, ExplorationMode::default());
    let b = short_run(LearnerKind::ScRmaxAuto, 4, 8000, ExplorationMode::default());
    assert_eq!(a, b);
    assert_eq!(a.final_n_types, 3);
    let rmax = short_run(LearnerKind::Rmax, 4, 8000, ExplorationMode::default());
    let (auto_err, rmax_err) = (
        a.model_error.last().unwrap(),
        rmax.model_error.last().unwrap(),
    );
    assert!(
        *auto_err < 0.5 * rmax_err,
        "auto {auto_err} rmax {rmax_err}"
    );
    assert!(a.type_stability.mean_ari > 0.99, "{:?}", a.type_stability);
}

#[test]
fn clusters_parse_and_pick_the_learner() {
    assert_eq!("auto".parse::<Clusters>(), Ok(Clusters::Auto));
    assert_eq!("5".parse::<Clusters>(), Ok(Clusters::Fixed(5)));
    assert!("0".parse::<Clusters>().is_err());
    assert!("many".parse::<Clusters>().is_err());
    assert_eq!(Clusters::Auto.to_string(), "auto");
    let params = LearnerParams {
        m: 10.0,
        n_types: 3,
        seed: 0,
        exploration: ExplorationMode::default(),
        likelihood: OutcomeLikelihood::Categorical,
        probe: true,
        vi: ValueIteration::default(),
    };
    let (kind, p) = Clusters::Fixed(7).sc_rmax(params);
    assert_eq!((kind, p.n_types), (LearnerKind::ScRmax, 7));
    let (kind, _) = Clusters::Auto.sc_rmax(params);
    assert_eq!(kind, LearnerKind::ScRmaxAuto);
    assert_eq!(
        "sc_rmax_auto".parse::<LearnerKind>(),
        Ok(LearnerKind::ScRmaxAuto)
    );
    assert_eq!(LearnerKind::ScRmaxAuto.name(), "sc_rmax_auto");
    let grid = GridWorld::new(GridConfig::default()).unwrap();
    let mut l = AnyLearner::new(kind, grid.spec(), &params, None).unwrap();
    assert_eq!(l.name(), "sc_rmax_auto");
    // Only `auto` on categorical outcomes probes (Eq. B3); told K and the snake's Gaussian
    // likelihood do not.
    let probe = |l: &AnyLearner| match l {
        AnyLearner::ScRmaxAuto(a) => a.config().types.exploration.probe,
        AnyLearner::ScRmax(t) => t.config().exploration.probe,
        _ => unreachable!("an SC-Rmax learner"),
    };
    assert!(probe(&l) > 0.0);
    let unprobed = LearnerParams {
        probe: false,
        ..params
    };
    let auto_unprobed = AnyLearner::new(kind, grid.spec(), &unprobed, None).unwrap();
    assert_eq!(probe(&auto_unprobed), 0.0);
    let told = AnyLearner::new(LearnerKind::ScRmax, grid.spec(), &params, None).unwrap();
    assert_eq!(probe(&told), 0.0);
    let gaussian = LearnerParams {
        likelihood: OutcomeLikelihood::snake(),
        ..params
    };
    let snake_env = agents::envs::snake::SnakeTaskConfig::default().spec();
    let on_the_snake = AnyLearner::new(kind, &snake_env, &gaussian, None).unwrap();
    assert_eq!(probe(&on_the_snake), 0.0);
    // Bad input is an error and leaves the counts alone.
    let good = Transition {
        state: 3,
        action: 1,
        outcome: 2,
        reward: 0.0,
        displacement: None,
    };
    l.observe(&good, 1.0).unwrap();
    let before = l.counts().clone();
    assert!(l.observe(&Transition { state: 256, ..good }, 1.0).is_err());
    assert!(l.observe(&Transition { outcome: 5, ..good }, 1.0).is_err());
    assert!(l.observe(&good, f64::NAN).is_err());
    assert!(l
        .replace_counts(CountTable::new(RamSpec::new(3, 4, 5)))
        .is_err());
    assert_eq!(l.counts(), &before);
    // It survives a checkpoint round trip through serde.
    l.update();
    let json = serde_json::to_string(&l).unwrap();
    let back: AnyLearner = serde_json::from_str(&json).unwrap();
    assert_eq!(back, l);
}

/// One step of the property test: which operation, on which states.
#[derive(Debug, Clone)]
enum Op {
    /// Adds samples of a law to a state.
    Observe {
        state: usize,
        law: usize,
        n: usize,
    },
    /// Wipes a state's data (a re-merge that dropped it).
    Forget {
        state: usize,
    },
    /// Reassigns a subset of states.
    Sweep {
        states: Vec<usize>,
    },
    FullSweep,
    Merge,
    Split,
}

const SMALL: RamSpec = RamSpec::new(12, 2, 3);

fn op() -> impl Strategy<Value = Op> {
    prop_oneof![
        (0..12usize, 0..3usize, 1..20usize).prop_map(|(state, law, n)| Op::Observe {
            state,
            law,
            n
        }),
        (0..12usize).prop_map(|state| Op::Forget { state }),
        proptest::collection::vec(0..12usize, 0..12).prop_map(|states| Op::Sweep { states }),
        Just(Op::FullSweep),
        Just(Op::Merge),
        Just(Op::Split),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(96))]

    /// No sequence of moves leaves an empty type, a type whose pooled counts or moments
    /// disagree with its members, or a state referencing a type that does not exist.
    #[test]
    fn no_move_leaves_an_empty_type_referenced(
        ops in proptest::collection::vec(op(), 1..40),
        alpha in 0.05f64..5.0,
        beta in 0.05f64..2.0,
        seed in 0u64..1000,
    ) {
        const LAWS: [[f64; 3]; 3] = [[0.8, 0.1, 0.1], [0.1, 0.8, 0.1], [0.3, 0.3, 0.4]];
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut counts = CountTable::new(SMALL);
        let mut c = CrpClustering::new(SMALL, CrpConfig { concentration: alpha, prior_strength: beta, relocation_prior: None });
        for op in ops {
            match op {
                Op::Observe { state, law, n } => {
                    let laws: Vec<f64> = [LAWS[law], LAWS[(law + 1) % 3]].concat();
                    add_samples(&mut counts, state, &laws, n, &mut rng);
                    c.repool(&counts);
                }
                Op::Forget { state } => {
                    let mut n = counts.as_slice().to_vec();
                    n[state * 6..(state + 1) * 6].fill(0.0);
                    counts = CountTable::from_vec(SMALL, n).unwrap();
                    c.repool(&counts);
                }
                Op::Sweep { states } => { c.sweep(&counts, &states); }
                Op::FullSweep => { c.full_sweep(&counts); }
                Op::Merge => { c.merge_pass(); }
                Op::Split => { c.split_pass(&counts); }
            }
            prop_assert_eq!(c.check(&counts), Ok(()));
            let k = c.n_types();
            for (s, &z) in c.assignment().iter().enumerate() {
                let has_data = (0..2).any(|a| counts.visits(s, a) > 0.0);
                if z != UNASSIGNED {
                    prop_assert!((z as usize) < k);
                    prop_assert!(has_data, "state {} without data holds type {}", s, z);
                }
            }
            prop_assert!(c.sizes().iter().all(|&n| n > 0));
        }
    }
}

/// `steps` samples of the CRP learner exploring the `n_types`-type grid of `seed` as fig3 runs
/// it, with or without the coherence probe (Eq. B3); returns the final `K` and the type map's
/// ARI against the truth over the visited states.
fn auto_on_the_grid(n_types: usize, seed: u64, steps: usize, probe: bool) -> (usize, f64) {
    let grid = GridConfig {
        n_types,
        seed,
        ..GridConfig::default()
    };
    let params = LearnerParams {
        probe,
        ..grid_params(seed, ExplorationMode::ModelBonus)
    };
    let trace = grid_run(LearnerKind::ScRmaxAuto, grid, steps, params);
    (trace.final_n_types, trace.final_type_ari)
}

#[test]
fn the_coherence_probe_lets_auto_tell_the_close_terrains_of_the_8_type_grid_apart() {
    // fig3 --types 8 --clusters auto --steps 20000, seeds 0 to 9: K = 8 on 4 seeds without the
    // probe, on 10 with it (docs/exploration.md, "The coherence probe"). Seed 0 is one of
    // the six where two close terrains stay merged without it.
    let (k_without, ari_without) = auto_on_the_grid(8, 0, 20_000, false);
    let (k_with, ari_with) = auto_on_the_grid(8, 0, 20_000, true);
    assert_eq!(k_without, 7, "ARI {ari_without}");
    assert_eq!(k_with, 8, "ARI {ari_with}");
    assert!(
        ari_with > ari_without + 0.05,
        "ARI {ari_with} with the probe, {ari_without} without"
    );
}
