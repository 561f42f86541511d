//! The snake MDP: determinism, consistency with eta, and terrain that the outcomes reveal.

use agents::envs::snake::N_OUTCOMES;
use agents::envs::Environment;
use agents::model::{ActionId, OutcomeId};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sim::config::SimConfig;
use sim::mdp::MultiSnakeMdp;
use sim::mdp::SnakeMdp;
use sim::snake::Drive;
use sim::terrain::{Terrain, TerrainType};
use sim::world::SnakeWorld;
use std::sync::Arc;

fn actions(seed: u64, n: usize, n_actions: usize) -> Vec<ActionId> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| rng.random_range(0..n_actions) as ActionId)
        .collect()
}

/// Snake 0's transitions and final body, bit for bit.
fn trace_of_snake_0(n_snakes: usize, seed: u64) -> (Vec<agents::envs::Step>, Vec<u64>) {
    let mut b = MultiSnakeMdp::new(SimConfig::default(), seed, n_snakes).unwrap();
    let seqs: Vec<Vec<ActionId>> = (0..n_snakes)
        .map(|k| actions(100 + k as u64, 25, 9))
        .collect();
    let mut steps = Vec::new();
    for t in 0..25 {
        let a: Vec<ActionId> = seqs.iter().map(|s| s[t]).collect();
        steps.push(b.step(&a)[0]);
    }
    let body = b.world().snake(0).centre_line(b.world().physics());
    (steps, body.iter().flatten().map(|v| v.to_bits()).collect())
}

#[test]
fn same_seed_same_trajectory_whatever_the_number_of_snakes() {
    let alone = trace_of_snake_0(1, 42);
    assert_eq!(alone, trace_of_snake_0(1, 42), "not reproducible");
    assert_eq!(
        alone,
        trace_of_snake_0(8, 42),
        "depends on the other snakes"
    );
    assert_ne!(alone.1, trace_of_snake_0(1, 43).1, "the seed has no effect");
}

#[test]
fn batches_on_threads_match_batches_in_sequence() {
    let run = |threads: usize| {
        let mut batches: Vec<MultiSnakeMdp> = (0..3)
            .map(|k| MultiSnakeMdp::new(SimConfig::default(), k, 4).unwrap())
            .collect();
        let mut out = vec![Vec::new(); 3];
        for t in 0..5 {
            let a: Vec<ActionId> = (0..4).map(|k| ((t * 4 + k) % 9) as ActionId).collect();
            sim::world::for_each_world(&mut batches, threads, |b| {
                b.step(&a);
            });
            for (k, b) in batches.iter().enumerate() {
                out[k].push(b.states().to_vec());
            }
        }
        out
    };
    assert_eq!(run(1), run(3));
}

#[test]
fn transitions_follow_eta_and_rarely_saturate() {
    let cfg = SimConfig::default();
    let mut b = MultiSnakeMdp::new(cfg, 7, 8).unwrap();
    let spec = b.spec().clone();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut moved = 0;
    for _ in 0..40 {
        let before = b.states().to_vec();
        let a: Vec<ActionId> = (0..8).map(|_| rng.random_range(0..9)).collect();
        let steps = b.step(&a);
        for (k, st) in steps.iter().enumerate() {
            assert_eq!(st.transition.state, before[k]);
            st.transition.validate(spec.ram.spec()).unwrap();
            let predicted = spec
                .ram
                .eta(st.transition.state, st.transition.outcome)
                .unwrap();
            moved += (predicted != st.transition.state) as usize;
            if !st.done {
                let sat = b.stats().saturated;
                assert!(predicted == st.next || sat > 0, "eta disagrees: {st:?}");
            }
        }
    }
    let stats = b.stats();
    assert_eq!(stats.transitions, 320);
    // About a quarter relocate (slow primitives mostly stay in their cell).
    assert!(moved > 40, "the snakes hardly relocate: {moved} of 320");
    assert!(
        stats.saturated * 20 < stats.transitions,
        "{} of {} relocations saturated",
        stats.saturated,
        stats.transitions
    );
}

#[test]
fn reaching_the_goal_ends_the_episode_at_the_start() {
    let mut cfg = SimConfig::default();
    cfg.mdp.start_cell = [1, 1];
    cfg.mdp.start_heading = 0;
    cfg.mdp.goals = vec![[2, 1]];
    cfg.mdp.hazards = vec![];
    cfg.terrain.layout = sim::config::LayoutSource::Rows(vec!["cccccccc".into(); 8]);
    let mut env = SnakeMdp::new(cfg, 3).unwrap();
    let start = env.spec().task.start;
    assert_eq!(env.state(), start);
    // Action 7 is (A = 1, phi = 0): straight ahead, toward the goal.
    let mut ended = None;
    for t in 0..10 {
        let st = env.step(7);
        if st.done {
            ended = Some((t, st));
            break;
        }
    }
    let (_, st) = ended.expect("the goal one cell ahead was never reached");
    assert!(st.transition.reward > 0.5);
    assert_eq!(st.next, start);
    assert_eq!(env.state(), start);
    assert_eq!(env.snakes().stats().episodes, 1);
}

#[test]
fn out_of_range_actions_are_clamped_and_counted() {
    let mut env = SnakeMdp::new(SimConfig::default(), 1).unwrap();
    let st = env.step(99);
    assert_eq!(st.transition.action, 8);
    assert_eq!(env.snakes().stats().bad_actions, 1);
}

/// Total variation distance between two outcome histograms.
fn tv(a: &[usize], b: &[usize]) -> f64 {
    let (na, nb) = (
        a.iter().sum::<usize>() as f64,
        b.iter().sum::<usize>() as f64,
    );
    a.iter()
        .zip(b)
        .map(|(x, y)| (*x as f64 / na - *y as f64 / nb).abs())
        .sum::<f64>()
        / 2.0
}

/// Permutation p-value of the TV distance between two samples of outcomes.
fn permutation_p(x: &[OutcomeId], y: &[OutcomeId], perms: usize, rng: &mut ChaCha8Rng) -> f64 {
    let hist = |s: &[OutcomeId]| {
        let mut h = vec![0usize; N_OUTCOMES];
        s.iter().for_each(|&o| h[o as usize] += 1);
        h
    };
    let observed = tv(&hist(x), &hist(y));
    let mut pooled: Vec<OutcomeId> = x.iter().chain(y).copied().collect();
    let mut at_least = 0;
    for _ in 0..perms {
        for i in (1..pooled.len()).rev() {
            pooled.swap(i, rng.random_range(0..=i));
        }
        let (px, py) = pooled.split_at(x.len());
        at_least += (tv(&hist(px), &hist(py)) >= observed - 1e-12) as usize;
    }
    (at_least + 1) as f64 / (perms + 1) as f64
}

/// Carpet and smooth floor give different outcome distributions for the same actions.
///
/// Test: permutation test on the total variation distance of the two outcome histograms,
/// 2000 permutations, level 0.01. Power: re-drawing both samples from their observed
/// distributions (parametric bootstrap, 100 replicates of 200 permutations), the test
/// rejects in at least 90% of replicates; the test asserts this power too, so a weak effect
/// cannot pass by luck.
#[test]
fn smooth_floor_outcomes_differ_from_carpet() {
    let cfg = SimConfig::default();
    let carpet = Arc::new(Terrain::uniform(&cfg.terrain, TerrainType::Carpet));
    let smooth = Arc::new(Terrain::uniform(&cfg.terrain, TerrainType::Smooth));
    let per = 8;
    let terrains: Vec<_> = (0..2 * per)
        .map(|k| {
            if k < per {
                carpet.clone()
            } else {
                smooth.clone()
            }
        })
        .collect();
    let mut b = MultiSnakeMdp::with_terrains(cfg, 5, terrains).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let (mut on_carpet, mut on_smooth) = (Vec::new(), Vec::new());
    for _ in 0..25 {
        // Snake k and snake k + per take the same action: only the terrain differs.
        let half: Vec<ActionId> = (0..per).map(|_| rng.random_range(0..9)).collect();
        let a: Vec<ActionId> = half.iter().chain(&half).copied().collect();
        for (k, st) in b.step(&a).iter().enumerate() {
            let o = st.transition.outcome;
            if k < per {
                on_carpet.push(o)
            } else {
                on_smooth.push(o)
            }
        }
    }
    assert_eq!(on_carpet.len(), 200);
    let p = permutation_p(&on_carpet, &on_smooth, 2000, &mut rng);
    assert!(p < 0.01, "no detectable difference: p = {p}");

    let draw = |sample: &[OutcomeId], rng: &mut ChaCha8Rng| -> Vec<OutcomeId> {
        (0..sample.len())
            .map(|_| sample[rng.random_range(0..sample.len())])
            .collect()
    };
    let rejections = (0..100)
        .filter(|_| {
            let (x, y) = (draw(&on_carpet, &mut rng), draw(&on_smooth, &mut rng));
            permutation_p(&x, &y, 200, &mut rng) < 0.01
        })
        .count();
    assert!(rejections >= 90, "power only {rejections}%");
}

/// Every transition carries the body's displacement over its own primitive, in the start
/// pose's frame (without a settle the hold is the whole primitive); the off-cell flag is the
/// task's on-cell rule applied to the start and end poses; and the wall flag tells a snake
/// pressing into the arena's wall from one in the middle.
#[test]
fn transitions_carry_the_displacement_and_wall_contact() {
    let task = SimConfig::default().task();
    let mut unsettled = SimConfig::default();
    unsettled.mdp.primitives.settle_s = 0.0;
    let mut b = MultiSnakeMdp::new(unsettled, 11, 6).unwrap();
    let mut off_cell = [0usize; 2];
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let pose = |b: &MultiSnakeMdp, k: usize| b.world().snake(k).pose(b.world().physics());
    let mut moved = 0.0f32;
    for _ in 0..20 {
        let before: Vec<_> = (0..6).map(|k| pose(&b, k)).collect();
        let a: Vec<ActionId> = (0..6).map(|_| rng.random_range(0..9)).collect();
        for (k, st) in b.step(&a).iter().enumerate() {
            let d = st
                .transition
                .displacement
                .expect("the snake measures its displacement");
            if st.done {
                continue;
            }
            let want = before[k].displacement_to(pose(&b, k), d.wall_contact);
            assert_eq!(d.off_cell, task.off_cell(before[k], pose(&b, k)), "{d:?}");
            off_cell[d.off_cell as usize] += 1;
            for (got, want) in d.components().iter().zip(want.components()) {
                assert!((got - want).abs() < 1e-5, "{d:?} vs {want:?}");
            }
            moved = moved.max(d.forward_m.hypot(d.lateral_m));
        }
    }
    assert!(moved > 0.05, "no snake moved more than {moved} m");
    assert!(
        off_cell[0] > 0 && off_cell[1] > 0,
        "on / off cell: {off_cell:?}"
    );

    let touched = |start_cell: [usize; 2], start_heading: usize| {
        let mut cfg = SimConfig::default();
        cfg.mdp.start_cell = start_cell;
        cfg.mdp.start_heading = start_heading;
        let mut b = MultiSnakeMdp::new(cfg, 3, 4).unwrap();
        b.step(&[7])
            .iter()
            .filter(|st| st.transition.displacement.unwrap().wall_contact)
            .count()
    };
    // Facing -x from the first column: the fastest straight primitive drives into the wall.
    assert_eq!(touched([0, 3], 2), 4);
    assert_eq!(touched([3, 3], 0), 0);
}

/// With a settle, a transition's relocation runs from the pose at the end of the settle
/// (the primitive's opening shape held for `settle_s`) to the end of the hold, as a world
/// driven by hand through the same two drives measures it; the state reached is the end's.
#[test]
fn with_a_settle_the_relocation_is_measured_from_the_settled_pose() {
    let cfg = SimConfig::default();
    let prims = cfg.mdp.primitives.clone();
    assert!(prims.settle_s > 0.0, "the default settles");
    let terrain = Arc::new(Terrain::from_config(&cfg.terrain).unwrap());
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    for action in [1usize, 5, 7] {
        let start = sim::mdp::start_pose(&cfg, cfg.terrain.cell_m, &mut rng);
        let mut mdp = MultiSnakeMdp::new(cfg.clone(), 0, 1).unwrap();
        mdp.place(0, start);
        let step = &mdp.step(&[action as ActionId])[0];
        let d = step.transition.displacement.unwrap();

        let mut world = SnakeWorld::new(&cfg);
        world.add_snake(Arc::clone(&terrain), start);
        let (gait, primitive) = (prims.gait, prims.primitives[action]);
        world.set_drive(0, Drive::Settle { gait, primitive });
        world.run(cfg.steps_per_settle());
        let settled = world.snake(0).pose(world.physics());
        world.set_drive(0, Drive::Gait { gait, primitive });
        world.run(cfg.steps_per_primitive());
        let end = world.snake(0).pose(world.physics());
        let want = settled.displacement_to(end, false);
        let whole = start.displacement_to(end, false);
        for (got, want) in d.components().iter().zip(want.components()) {
            assert!(
                (got - want).abs() < 1e-5,
                "action {action}: {d:?} vs {want:?}"
            );
        }
        let apart: f32 = d
            .components()
            .iter()
            .zip(whole.components())
            .map(|(a, b)| (a - b).abs())
            .sum();
        assert!(apart > 1e-3, "action {action}: the settle moved nothing");
    }
}
