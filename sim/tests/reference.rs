//! The reference model of the physics snake MDP (`sim::reference`): it fills every pair, does
//! not depend on the thread count, states its own error honestly, and scores learners.

use agents::experiment::next_state_l1;
use agents::planning::ValueIteration;
use sim::config::SimConfig;
use sim::mdp::MultiSnakeMdp;
use sim::reference::{cache_path, estimate, load_or_estimate, open_states};
use sim::reference::{ReferenceModel, ReferencePlan, ReferenceScore};
use sim::terrain::Terrain;
use sim::type_map::{cell_terrains, oracle_types};
use std::sync::OnceLock;

/// A 4 x 4 arena with the goal in the far corner and three primitives: 60 open states.
fn small() -> SimConfig {
    let mut cfg = SimConfig::default();
    cfg.terrain.nx = 4;
    cfg.terrain.ny = 4;
    cfg.mdp.start_cell = [0, 0];
    cfg.mdp.goals = vec![[3, 3]];
    cfg.mdp.hazards = vec![];
    cfg.mdp.primitives.primitives = vec![
        cfg.mdp.primitives.primitives[4],
        cfg.mdp.primitives.primitives[6],
        cfg.mdp.primitives.primitives[8],
    ];
    cfg
}

fn plan(samples_per_pair: usize, seed: u64) -> ReferencePlan {
    ReferencePlan {
        samples_per_pair,
        walk: 4,
        seed,
    }
}

/// Reference `seed` of the small arena, 24 samples a pair, estimated once per test binary.
fn reference(seed: u64) -> &'static ReferenceModel {
    static REFS: [OnceLock<ReferenceModel>; 2] = [OnceLock::new(), OnceLock::new()];
    REFS[seed as usize].get_or_init(|| estimate(&small(), &plan(24, seed), 2).unwrap())
}

#[test]
fn every_open_pair_is_filled_and_threads_do_not_change_the_estimate() {
    let cfg = small();
    let one = estimate(&cfg, &plan(4, 7), 1).unwrap();
    let two = estimate(&cfg, &plan(4, 7), 2).unwrap();
    assert_eq!(one.probs, two.probs);
    assert_eq!(one.samples, two.samples);
    let spec = MultiSnakeMdp::new(cfg, 0, 1).unwrap().spec().clone();
    let rs = *spec.ram.spec();
    let open = open_states(&spec);
    assert_eq!(open.len(), 60);
    for &s in &open {
        for a in 0..rs.n_actions {
            assert!(one.samples[s * rs.n_actions + a] >= 4, "pair ({s}, {a})");
            let row = &one.probs[rs.sao(s, a, 0)..rs.sao(s, a, 0) + rs.n_outcomes];
            assert!((row.iter().sum::<f64>() - 1.0).abs() < 1e-9);
        }
    }
    let bad = ReferencePlan {
        samples_per_pair: 1,
        ..plan(4, 7)
    };
    assert!(estimate(&small(), &bad, 1).is_err());
}

#[test]
fn two_independent_references_differ_as_their_stated_error_predicts() {
    // Two independent n-sample estimates differ by sqrt(2) e_n, and each states e_n from its
    // own halves (`ReferenceModel::error`).
    let (a, b) = (reference(0), reference(1));
    let spec = MultiSnakeMdp::new(small(), 0, 1).unwrap().spec().clone();
    let rs = *spec.ram.spec();
    let open = open_states(&spec);
    let mut l1 = 0.0;
    for &s in &open {
        for act in 0..rs.n_actions {
            let i = rs.sao(s, act, 0);
            let h = rs.n_outcomes;
            l1 += next_state_l1(&spec.ram, s, &a.probs[i..i + h], &b.probs[i..i + h]);
        }
    }
    let measured = l1 / (open.len() * rs.n_actions) as f64 / 2f64.sqrt();
    let stated = (a.error() + b.error()) / 2.0;
    assert!(
        (0.75..1.33).contains(&(measured / stated)),
        "measured error {measured:.3}, stated {stated:.3}"
    );
}

#[test]
fn the_type_floor_and_the_reference_policy_are_what_pooling_by_terrain_gives() {
    let r = reference(0);
    let spec = MultiSnakeMdp::new(small(), 0, 1).unwrap().spec().clone();
    let terrain = Terrain::from_config(&small().terrain).unwrap();
    let types = oracle_types(&cell_terrains(&terrain), spec.sites.n_frames());
    let score = ReferenceScore::new(&r.probs, &spec, ValueIteration::default(), &types);
    let n = spec.ram.spec().n_states;
    // Every state its own type: pooling changes nothing.
    let own: Vec<u32> = (0..n as u32).collect();
    assert!(score.type_floor(&own) < 1e-12);
    // One type for the whole arena is worse than the terrain's types.
    let terrains = score.type_floor(&types);
    assert!(
        score.type_floor(&vec![0; n]) > terrains + 0.05,
        "{terrains}"
    );
    // The reference policy is the optimum of the pooled laws, and no policy beats the
    // per-pair optimum on the per-pair laws.
    let pooled = score.pooled(&types);
    assert_eq!(score.optimal_policy_on(&pooled), score.reference_policy());
    assert!(score.reference_value() <= score.per_pair_optimum() + 1e-9);
    assert!(score.random_value() < score.reference_value());
}

#[test]
fn a_damaged_or_misshapen_cache_is_estimated_again() {
    let dir = std::env::temp_dir().join(format!("snake-reference-{}", std::process::id()));
    let (cfg, plan) = (small(), plan(2, 3));
    let (first, cached) = load_or_estimate(&cfg, &plan, &dir, 2).unwrap();
    assert!(!cached);
    let (again, cached) = load_or_estimate(&cfg, &plan, &dir, 2).unwrap();
    assert!(cached);
    assert_eq!(again, first);
    // A file that parses but holds laws of another shape, or that does not parse at all.
    let path = cache_path(&dir, &cfg, &plan);
    let mut short = first.clone();
    short.probs.truncate(10);
    std::fs::write(&path, serde_json::to_vec(&short).unwrap()).unwrap();
    let (fresh, cached) = load_or_estimate(&cfg, &plan, &dir, 2).unwrap();
    assert!(!cached);
    assert_eq!(fresh.probs, first.probs);
    std::fs::write(&path, b"{ not json").unwrap();
    assert!(!load_or_estimate(&cfg, &plan, &dir, 2).unwrap().1);
    std::fs::remove_dir_all(&dir).unwrap();
}
