//! The separability benchmark on a small sample: carpet and sand are told apart by a single
//! relocation, a terrain against an independent sample of itself carries next to nothing, and
//! the numbers do not depend on the thread count.

use sim::config::SimConfig;
use sim::separability::{sample_terrains, SamplingPlan, SeparabilityReport};
use sim::terrain::TerrainType;

/// 16 samples per key (64 per action pooled) take about 6 s on two threads. Measured with
/// seed 3: carpet-sand pooled, continuous C = 187 nats for the best action and 13 for a
/// random one (n = 0.02 and 0.23 samples per state), categorical 0.30 and 0.15; carpet
/// against carpet 0.053 and 0.027 continuous, about the estimation bias of two 64-sample
/// 3-D fits (Δμ alone gives 3/(4·64) = 0.012 per action). The bounds leave a factor 4.
#[test]
fn carpet_and_sand_separate_and_a_terrain_does_not_separate_from_itself() {
    let cfg = SimConfig::default();
    let plan = SamplingPlan {
        samples_per_key: 16,
        seed: 3,
        threads: 2,
    };
    let terrains = [TerrainType::Carpet, TerrainType::Sand, TerrainType::Carpet];
    let samples = sample_terrains(&cfg, &terrains, &plan).unwrap();
    for s in &samples {
        assert!(s.keys.iter().flatten().all(|k| k.len() == 16));
    }
    let r = SeparabilityReport::new(&cfg, &plan, &samples);
    let (sand, itself) = (&r.pairs[0].pooled.summary, &r.pairs[1].pooled.summary);
    assert_eq!(r.pairs[1].terrains, [TerrainType::Carpet; 2]);
    println!("carpet-sand {sand:?}\ncarpet-carpet {itself:?}");

    // One relocation tells carpet from sand, even with a random action.
    assert!(sand.samples_best_action.continuous < 0.1);
    assert!(sand.samples_random_action.continuous < 1.0);
    assert!(r.pairs[0].worst_sector.samples_random_action.continuous < 1.0);
    // The continuous relocation carries far more than the cell-crossing outcome.
    assert!(sand.random_action.continuous > 20.0 * sand.random_action.categorical);
    assert!(sand.samples_random_action.categorical > 5.0);

    // Two samples of carpet: near zero, and hundreds of samples per state to "separate".
    assert!(itself.best_action.continuous < 0.2);
    assert!(itself.random_action.continuous < 0.1);
    assert!(itself.random_action.categorical < 0.1);
    assert!(itself.samples_random_action.continuous > 30.0);
    assert!(itself.random_action.continuous < 0.01 * sand.random_action.continuous);
}

#[test]
fn the_sample_does_not_depend_on_the_thread_count() {
    let cfg = SimConfig::default();
    let plan = |threads| SamplingPlan {
        samples_per_key: 2,
        seed: 9,
        threads,
    };
    let terrains = [TerrainType::Slope, TerrainType::Smooth];
    let one = sample_terrains(&cfg, &terrains, &plan(1)).unwrap();
    assert_eq!(one, sample_terrains(&cfg, &terrains, &plan(2)).unwrap());
    let other_seed = SamplingPlan {
        seed: 10,
        ..plan(1)
    };
    assert_ne!(one, sample_terrains(&cfg, &terrains, &other_seed).unwrap());
}
