//! Sampling the reference: placed snakes walking the least-sampled actions, each world
//! filling its share of every pair (the module docs of [`super`]).

use super::{cache_key, law, open_states, ReferenceModel, ReferencePlan, FORMAT};
use super::{SNAKES_PER_WORLD, WALL_CLEARANCE_M, WORLDS};
use crate::config::SimConfig;
use crate::mdp::MultiSnakeMdp;
use crate::terrain::Terrain;
use crate::world::map_jobs;
use agents::envs::snake::{Pose2, SnakeGrid};
use agents::experiment::next_state_l1;
use agents::hash::stream_seed;
use agents::model::{ActionId, StateId};
use anyhow::bail;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::{FRAC_PI_2, FRAC_PI_4};
use std::sync::Arc;

/// Per-world sample counts: `halves[i]` holds the outcome counts of every other sample.
struct WorldCounts {
    halves: [Vec<u32>; 2],
    samples: Vec<u32>,
    transitions: u64,
}

/// Estimates the reference model of `cfg`'s layout (module docs) on `threads` threads.
pub fn estimate(
    cfg: &SimConfig,
    plan: &ReferencePlan,
    threads: usize,
) -> anyhow::Result<ReferenceModel> {
    if plan.samples_per_pair < 2 || plan.walk == 0 {
        bail!("a reference needs at least 2 samples per pair and walks of at least 1 primitive");
    }
    let t0 = std::time::Instant::now();
    let terrain = Arc::new(Terrain::from_config(&cfg.terrain)?);
    let target = plan.samples_per_pair.div_ceil(WORLDS) as u32;
    let worlds: Vec<u64> = (0..WORLDS as u64).collect();
    let worlds = map_jobs(&worlds, threads, |&w| {
        fill_world(cfg, Arc::clone(&terrain), plan, w, target)
    })
    .into_iter()
    .collect::<anyhow::Result<Vec<_>>>()?;
    let spec = cfg.task().spec();
    let rs = *spec.ram.spec();
    let (na, h) = (rs.n_actions, rs.n_outcomes);
    let mut halves = [
        vec![0u32; rs.n_states * na * h],
        vec![0u32; rs.n_states * na * h],
    ];
    let mut samples = vec![0u32; rs.n_states * na];
    let mut transitions = 0;
    for w in &worlds {
        for (all, part) in halves.iter_mut().zip(&w.halves) {
            all.iter_mut().zip(part).for_each(|(a, p)| *a += p);
        }
        samples
            .iter_mut()
            .zip(&w.samples)
            .for_each(|(a, p)| *a += p);
        transitions += w.transitions;
    }
    let mut probs = Vec::with_capacity(rs.n_states * na * h);
    let mut l1 = 0.0;
    let open = open_states(&spec).len();
    for s in 0..rs.n_states {
        for a in 0..na {
            let i = rs.sao(s, a, 0);
            let both: Vec<u32> = (0..h)
                .map(|o| halves[0][i + o] + halves[1][i + o])
                .collect();
            probs.extend(law(&both));
            if !spec.task.terminal[s] {
                let (p, q) = (law(&halves[0][i..i + h]), law(&halves[1][i..i + h]));
                l1 += next_state_l1(&spec.ram, s, &p, &q);
            }
        }
    }
    Ok(ReferenceModel {
        format: FORMAT,
        key: cache_key(cfg, plan),
        plan: *plan,
        probs,
        samples,
        half_counts: halves,
        split_half_l1: l1 / (open * na).max(1) as f64,
        transitions,
        seconds: t0.elapsed().as_secs_f64(),
    })
}

/// A uniform pose of state `s` (module docs).
fn uniform_pose(grid: SnakeGrid, cell_m: f64, s: StateId, rng: &mut ChaCha8Rng) -> Pose2 {
    let c = grid.decode(s);
    let (w, hgt) = (grid.nx as f64 * cell_m, grid.ny as f64 * cell_m);
    let clear = |v: f64, max: f64| v.clamp(WALL_CLEARANCE_M, max - WALL_CLEARANCE_M);
    Pose2 {
        x: clear((c.x as f64 + rng.random::<f64>()) * cell_m, w),
        y: clear((c.y as f64 + rng.random::<f64>()) * cell_m, hgt),
        theta: c.heading as f64 * FRAC_PI_2 + rng.random_range(-FRAC_PI_4..FRAC_PI_4),
    }
}

/// World `w`'s share: at least `target` samples of every non-terminal pair.
fn fill_world(
    cfg: &SimConfig,
    terrain: Arc<Terrain>,
    plan: &ReferencePlan,
    w: u64,
    target: u32,
) -> anyhow::Result<WorldCounts> {
    let mut mdp = MultiSnakeMdp::with_terrains(
        cfg.clone(),
        stream_seed(plan.seed, w, 0),
        vec![Arc::clone(&terrain); SNAKES_PER_WORLD],
    )?;
    let spec = mdp.spec().clone();
    let rs = *spec.ram.spec();
    let (na, h) = (rs.n_actions, rs.n_outcomes);
    let grid = mdp.grid();
    let open = open_states(&spec);
    let mut rng = ChaCha8Rng::seed_from_u64(stream_seed(plan.seed, w, 1));
    let mut counts = WorldCounts {
        halves: [vec![0; rs.n_states * na * h], vec![0; rs.n_states * na * h]],
        samples: vec![0; rs.n_states * na],
        transitions: 0,
    };
    // A world that walks twenty times what a perfect allocation needs is stuck.
    let max_rounds = 20 * open.len() * na * target as usize / SNAKES_PER_WORLD + 100;
    let mut walked = vec![plan.walk; SNAKES_PER_WORLD];
    for round in 0.. {
        let lacking: Vec<usize> = open
            .iter()
            .copied()
            .filter(|&s| (0..na).any(|a| counts.samples[s * na + a] < target))
            .collect();
        if lacking.is_empty() {
            break;
        }
        if round >= max_rounds {
            bail!(
                "the reference sampler filled only {} of {} states in {round} rounds",
                open.len() - lacking.len(),
                open.len()
            );
        }
        for (k, steps) in walked.iter_mut().enumerate() {
            if *steps >= plan.walk {
                let s = lacking[rng.random_range(0..lacking.len())] as StateId;
                mdp.place(k, uniform_pose(grid, terrain.cell_m(), s, &mut rng));
                *steps = 0;
            }
        }
        let actions: Vec<ActionId> = mdp
            .states()
            .iter()
            .map(|&s| {
                let n = &counts.samples[s as usize * na..(s as usize + 1) * na];
                let least = *n.iter().min().unwrap_or(&0);
                let ties: Vec<usize> = (0..na).filter(|&a| n[a] == least).collect();
                ties[rng.random_range(0..ties.len())] as ActionId
            })
            .collect();
        for (k, step) in mdp.step(&actions).into_iter().enumerate() {
            let t = step.transition;
            let pair = t.state as usize * na + t.action as usize;
            let half = (counts.samples[pair] % 2) as usize;
            counts.halves[half][pair * h + t.outcome as usize] += 1;
            counts.samples[pair] += 1;
            counts.transitions += 1;
            walked[k] = if step.done { plan.walk } else { walked[k] + 1 };
        }
    }
    Ok(counts)
}
