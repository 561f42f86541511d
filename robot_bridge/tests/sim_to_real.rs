//! Sim-to-real: pretrain on the sim, fine-tune on virtual-robot data with the learner's
//! sim-prior rule (`agents::model::SimToReal`), and compare both models with the virtual
//! robot's true outcome laws T_k(a) (estimated from many held-out samples), by L1 error per
//! terrain type k and action a.
//!
//! Every sample is one held primitive from a snake on a uniform terrain of type k, so the
//! outcome law of (k, a) is measured without the clustering problem (which SC-Rmax solves
//! separately); the arena is 9x9 cells with the border cells as goals and the start in the
//! centre, so no relocation is ever clamped by a wall.

use agents::envs::snake::N_OUTCOMES;
use agents::model::SimToReal;
use agents::model::{CountTable, RamSpec, Transition};
use robot_bridge::hardware::RealityGap;
use sim::config::SimConfig;
use sim::mdp::MultiSnakeMdp;
use sim::terrain::{Terrain, TerrainType};
use std::sync::Arc;

const N_TYPES: usize = 4;

fn arena() -> SimConfig {
    let mut c = SimConfig::default();
    c.terrain.nx = 9;
    c.terrain.ny = 9;
    c.mdp.start_cell = [4, 4];
    c.mdp.hazards.clear();
    c.mdp.goals = (0..9)
        .flat_map(|i| [[i, 0], [i, 8], [0, i], [8, i]])
        .collect();
    c
}

/// `samples` outcomes of every (type, action) under physics `cfg`, as a table with the
/// type as the "state".
fn sample(cfg: &SimConfig, seed: u64, samples: usize) -> CountTable {
    let n_actions = cfg.mdp.primitives.len();
    let mut terrains = Vec::new();
    let mut labels = Vec::new();
    for (k, t) in TerrainType::ALL.into_iter().enumerate() {
        let terrain = Arc::new(Terrain::uniform(&cfg.terrain, t));
        for a in 0..n_actions {
            terrains.push(terrain.clone());
            labels.push((k as u32, a as u16));
        }
    }
    let mut batch = MultiSnakeMdp::with_terrains(cfg.clone(), seed, terrains).unwrap();
    let actions: Vec<u16> = labels.iter().map(|l| l.1).collect();
    let mut table = CountTable::new(RamSpec {
        n_states: N_TYPES,
        n_actions,
        n_outcomes: N_OUTCOMES,
    });
    for _ in 0..samples {
        for (step, &(k, a)) in batch.step(&actions).iter().zip(&labels) {
            let t = Transition {
                state: k,
                action: a,
                outcome: step.transition.outcome,
                reward: 0.0,
                displacement: None,
            };
            table.observe(&t, 1.0).unwrap();
        }
    }
    table
}

fn law(t: &CountTable, k: usize, a: usize) -> Vec<f64> {
    let n = t.visits(k, a);
    t.row(k, a).iter().map(|c| c / n).collect()
}

fn l1(p: &[f64], q: &[f64]) -> f64 {
    p.iter().zip(q).map(|(a, b)| (a - b).abs()).sum()
}

#[test]
fn fine_tuning_on_the_virtual_robot_moves_the_model_toward_its_true_laws() {
    let sim_cfg = arena();
    let real_cfg = RealityGap::default().apply(&sim_cfg);
    let (sim, real, truth) = std::thread::scope(|s| {
        let sim = s.spawn(|| sample(&sim_cfg, 1, 150));
        let real = s.spawn(|| sample(&real_cfg, 2, 40));
        let truth = sample(&real_cfg, 3, 150);
        (sim.join().unwrap(), real.join().unwrap(), truth)
    });
    let rule = SimToReal {
        prior_strength: 10.0,
        real_weight: 1.0,
    };
    let tuned = rule.merge(&sim, &real).unwrap();
    let n_actions = sim_cfg.mdp.primitives.len();
    let (mut sum_sim, mut sum_tuned, mut better) = (0.0, 0.0, 0);
    println!("type action  L1(sim-only)  L1(fine-tuned)");
    for k in 0..N_TYPES {
        for a in 0..n_actions {
            let t = law(&truth, k, a);
            let e_sim = l1(&law(&sim, k, a), &t);
            let e_tuned = l1(&law(&tuned, k, a), &t);
            println!("{:?} {a}  {e_sim:.3}  {e_tuned:.3}", TerrainType::ALL[k]);
            sum_sim += e_sim;
            sum_tuned += e_tuned;
            better += (e_tuned < e_sim) as usize;
        }
    }
    let pairs = (N_TYPES * n_actions) as f64;
    let (mean_sim, mean_tuned) = (sum_sim / pairs, sum_tuned / pairs);
    println!(
        "mean L1: sim-only {mean_sim:.3}, fine-tuned {mean_tuned:.3}; fine-tuned better in {better} of {pairs} (type, action) pairs"
    );
    assert!(
        mean_tuned < 0.8 * mean_sim,
        "fine-tuned {mean_tuned:.3} vs sim-only {mean_sim:.3}"
    );
    assert!(
        better as f64 >= 0.75 * pairs,
        "better in {better} of {pairs}"
    );
}
