//! Sim-to-real: pretrain on the sim, fine-tune on virtual-robot data with the learner's
//! sim-prior rule (`agents::model::SimToReal`), and compare both models with the virtual
//! robot's true laws of each terrain type k and action a (estimated from many held-out
//! samples), reported per type: the L1 error of the outcome law T_k(a), and the error of the
//! mean continuous relocation (forward, lateral, turn) that the transitions carry, in units
//! of the snake prior's spreads (2 cm, 2 cm, 0.05 rad; `OutcomeLikelihood::snake`), which is
//! what the snake's SC-Rmax clusters on.
//!
//! Every sample is one held primitive from a snake on a uniform terrain of type k, so the
//! outcome law of (k, a) is measured without the clustering problem (which SC-Rmax solves
//! separately); the arena is 9x9 cells with the border cells as goals and the start in the
//! centre, so no relocation is ever clamped by a wall.

use agents::clustering::mean_gap;
use agents::envs::snake::N_OUTCOMES;
use agents::learners::OutcomeLikelihood;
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
    let mut table = CountTable::new(RamSpec::new(N_TYPES, n_actions, N_OUTCOMES));
    for _ in 0..samples {
        for (step, &(k, a)) in batch.step(&actions).iter().zip(&labels) {
            let t = Transition {
                state: k,
                action: a,
                outcome: step.transition.outcome,
                reward: 0.0,
                displacement: step.transition.displacement,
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

/// The distance of two tables' mean relocations of `(k, a)` in prior spreads.
fn relocation_error(t: &CountTable, truth: &CountTable, k: usize, a: usize) -> f64 {
    let OutcomeLikelihood::Gaussian(prior) = OutcomeLikelihood::snake() else {
        unreachable!("the snake's likelihood is Gaussian")
    };
    let (m, m_true) = (t.moments().get(k, a), truth.moments().get(k, a));
    mean_gap(m, m_true, &prior.scale)
        .expect("every (type, action) has relocations")
        .sqrt()
}

/// Sums of one error over a type's actions: sim-only, fine-tuned, and pairs improved.
#[derive(Default)]
struct TypeErrors {
    sim: f64,
    tuned: f64,
    better: usize,
}

impl TypeErrors {
    fn add(&mut self, e_sim: f64, e_tuned: f64) {
        self.sim += e_sim;
        self.tuned += e_tuned;
        self.better += (e_tuned < e_sim) as usize;
    }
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
    let mut outcome = Vec::new();
    let mut relocation = Vec::new();
    for k in 0..N_TYPES {
        let (mut o, mut r) = (TypeErrors::default(), TypeErrors::default());
        for a in 0..n_actions {
            let t = law(&truth, k, a);
            o.add(l1(&law(&sim, k, a), &t), l1(&law(&tuned, k, a), &t));
            r.add(
                relocation_error(&sim, &truth, k, a),
                relocation_error(&tuned, &truth, k, a),
            );
        }
        outcome.push(o);
        relocation.push(r);
    }
    let per_type = n_actions as f64;
    println!("type      L1 outcome law: sim-only  fine-tuned | mean relocation (prior spreads): sim-only  fine-tuned");
    for k in 0..N_TYPES {
        let (o, r) = (&outcome[k], &relocation[k]);
        println!(
            "{:<9} {:>9.3} {:>11.3} | {:>9.2} {:>11.2}",
            format!("{:?}", TerrainType::ALL[k]),
            o.sim / per_type,
            o.tuned / per_type,
            r.sim / per_type,
            r.tuned / per_type
        );
    }
    let pairs = (N_TYPES * n_actions) as f64;
    for (what, errors) in [("outcome law", &outcome), ("relocation", &relocation)] {
        let mean_sim = errors.iter().map(|e| e.sim).sum::<f64>() / pairs;
        let mean_tuned = errors.iter().map(|e| e.tuned).sum::<f64>() / pairs;
        let better: usize = errors.iter().map(|e| e.better).sum();
        println!(
            "{what}: mean error sim-only {mean_sim:.3}, fine-tuned {mean_tuned:.3}; fine-tuned better in {better} of {pairs} (type, action) pairs"
        );
        assert!(
            mean_tuned < 0.8 * mean_sim,
            "{what}: fine-tuned {mean_tuned:.3} vs sim-only {mean_sim:.3}"
        );
        assert!(
            better as f64 >= 0.75 * pairs,
            "{what}: better in {better} of {pairs}"
        );
        for (k, e) in errors.iter().enumerate() {
            assert!(
                e.tuned < e.sim,
                "{what}: fine-tuning made {:?} worse ({:.3} against {:.3})",
                TerrainType::ALL[k],
                e.tuned / per_type,
                e.sim / per_type
            );
        }
    }
}
