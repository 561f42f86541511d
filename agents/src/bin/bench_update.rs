//! Benchmark of one learner update (one EM sweep plus a warm-started planning update) for
//! SC-Rmax on the 16x16 grid and on the 2048-state heading grid (9 actions, 27 outcomes),
//! and of SC-Rmax learning `K` (CRP reclustering plus the same planning) on the 2048 states;
//! also both on the snake MDP's states (cells x 4 headings) of a 4x and a 16x larger arena.
//! SC-Rmax runs with its default `model-bonus` exploration and, on the same counts in the same
//! run, with the paper's `rmax-state`, so the cost of the bonus is a ratio of one run.
//! Prints the figures; `--json PATH` writes them as one JSON object.

use agents::envs::categorical;
use agents::envs::{heading_grid, PlantedModel};
use agents::envs::{GridConfig, GridWorld};
use agents::experiment::percentile;
use agents::learners::Learner;
use agents::learners::{Exploration, ExplorationMode, ScRmax, ScRmaxConfig};
use agents::learners::{ScRmaxAuto, ScRmaxAutoConfig};
use agents::model::CountTable;
use agents::model::EnvSpec;
use agents::model::Transition;
use clap::Parser;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::json;
use std::path::PathBuf;
use std::time::Instant;

/// Time SC-Rmax's update (EM sweep + warm-started value iteration), single-threaded, and that
/// of SC-Rmax learning K (CRP reclustering + the same planning).
#[derive(Parser, Debug)]
#[command(version, about)]
struct Args {
    /// Write the figures as one JSON object here.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Timed updates per case (the median is reported).
    #[arg(long, default_value_t = 200)]
    reps: usize,
}

/// Known-ness threshold of every case.
const M: f64 = 46.0;

/// Median, 90th percentile and max of the update time in ms, each update after one new
/// transition (what the learner does online). Every 100th update includes SC-Rmax's
/// restart test (for `auto`: the split/merge test; every 20th a full reassignment sweep);
/// the median is the steady-state cost.
fn time_updates(
    env: &EnvSpec,
    mut learner: impl Learner,
    counts: CountTable,
    reps: usize,
) -> (f64, f64, f64, usize) {
    let spec = *env.ram.spec();
    learner.replace_counts(counts).expect("same shape");
    for _ in 0..20 {
        learner.update();
    }
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut ms = Vec::with_capacity(reps);
    for _ in 0..reps {
        let t = Transition {
            state: rng.random_range(0..spec.n_states) as u32,
            action: rng.random_range(0..spec.n_actions) as u16,
            outcome: rng.random_range(0..spec.n_outcomes) as u16,
            reward: 0.0,
            displacement: None,
        };
        learner.observe(&t, 1.0).expect("valid transition");
        let start = Instant::now();
        learner.update();
        ms.push(start.elapsed().as_secs_f64() * 1e3);
    }
    ms.sort_by(f64::total_cmp);
    let k = learner.n_types();
    let pct = |q| percentile(&ms, q).expect("at least one timed update");
    (pct(0.5), pct(0.9), pct(1.0), k)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args = Args::parse();
    let grid = GridWorld::new(GridConfig::default())?;
    let grid_env = agents::envs::Environment::spec(&grid).clone();
    // Counts from the grid's own true laws: 20 samples per open state.
    let mut grid_counts = CountTable::new(*grid_env.ram.spec());
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for s in grid.eval_states() {
        for _ in 0..20 {
            let a = rng.random_range(0..4);
            let o = categorical(
                &grid.true_probs()[(s * 4 + a) * 5..(s * 4 + a + 1) * 5],
                rng.random(),
            );
            grid_counts.observe(
                &Transition {
                    state: s as u32,
                    action: a as u16,
                    outcome: o as u16,
                    reward: 0.0,
                    displacement: None,
                },
                1.0,
            )?;
        }
    }
    let fixed = |env: &EnvSpec, k: usize| ScRmax::new(env, ScRmaxConfig::new(k, M, 7));
    let paper = |env: &EnvSpec, k: usize| {
        let cfg = ScRmaxConfig {
            exploration: Exploration::new(ExplorationMode::RmaxState),
            neighbour_coupling: 0.0,
            ..ScRmaxConfig::new(k, M, 7)
        };
        ScRmax::new(env, cfg)
    };
    let (g50, g90, gmax, _) = time_updates(
        &grid_env,
        fixed(&grid_env, 3)?,
        grid_counts.clone(),
        args.reps,
    );
    let (gp50, _, _, _) = time_updates(&grid_env, paper(&grid_env, 3)?, grid_counts, args.reps);

    let big = PlantedModel::plant(heading_grid(16, 16, 8)?, 4, 64, 11);
    let big_counts = big.sample_counts(20, 5)?;
    let (b50, b90, bmax, _) =
        time_updates(&big.env, fixed(&big.env, 4)?, big_counts.clone(), args.reps);
    let (bp50, _, _, _) =
        time_updates(&big.env, paper(&big.env, 4)?, big_counts.clone(), args.reps);
    let auto = ScRmaxAuto::new(&big.env, ScRmaxAutoConfig::new(M, 7))?;
    let (a50, a90, amax, a_k) = time_updates(&big.env, auto, big_counts, args.reps);

    // The snake MDP's state space (8 x 8 cells x 4 headings), and on a 4x and a 16x larger
    // arena: 256, 1024 and 4096 states, K = 4 told and learned (deploy/README.md, "Scale").
    let mut arenas = serde_json::Map::new();
    for (name, side) in [
        ("snake_arena_x1", 8),
        ("snake_arena_x4", 16),
        ("snake_arena_x16", 32),
    ] {
        let arena = PlantedModel::plant(heading_grid(side, side, 4)?, 4, 64, 11);
        let counts = arena.sample_counts(20, 5)?;
        let (told, _, _, _) =
            time_updates(&arena.env, fixed(&arena.env, 4)?, counts.clone(), args.reps);
        let auto = ScRmaxAuto::new(&arena.env, ScRmaxAutoConfig::new(M, 7))?;
        let (learned, _, _, _) = time_updates(&arena.env, auto, counts, args.reps);
        let n = arena.env.ram.spec().n_states;
        println!("{name} ({n} states): update median {told:.3} ms, auto {learned:.3} ms");
        arenas.insert(
            name.to_owned(),
            json!({ "n_states": n, "update_ms": told, "auto_update_ms": learned }),
        );
    }

    let out = json!({
        "grid16_update_ms": g50,
        "grid16_update_p90_ms": g90,
        "grid16_update_max_ms": gmax,
        "s2048_update_ms": b50,
        "s2048_update_p90_ms": b90,
        "s2048_update_max_ms": bmax,
        "s2048_auto_update_ms": a50,
        "s2048_auto_update_p90_ms": a90,
        "s2048_auto_update_max_ms": amax,
        "s2048_auto_over_fixed_ratio": a50 / b50,
        "grid16_rmax_state_update_ms": gp50,
        "grid16_model_bonus_over_rmax_state_ratio": g50 / gp50,
        "s2048_rmax_state_update_ms": bp50,
        "s2048_model_bonus_over_rmax_state_ratio": b50 / bp50,
        "s2048_auto_n_types": a_k,
        "snake_arenas": arenas,
        "reps": args.reps,
        "what": "median wall time of ScRmax::update (one damped EM sweep + refresh + warm-started Gauss-Seidel value iteration, tol 1e-6) after one new transition, model-bonus exploration unless named rmax_state; grid16: 256 states x 4 actions x 5 outcomes, K=3; s2048: 2048 states x 9 actions x 27 outcomes, K=4, 20 samples per state; s2048_auto: ScRmaxAuto::update (CRP reassignment of the changed site, a full sweep every 20 updates, split/merge and an EM proposal of K + 1 every 100, then the SC-Rmax update at the CRP's K) on the same counts, K learned",
    });
    println!("grid16 update: median {g50:.3} ms  p90 {g90:.3} ms  max {gmax:.3} ms");
    println!(
        "grid16 rmax-state: median {gp50:.3} ms  model-bonus / rmax-state {:.2}",
        g50 / gp50
    );
    println!("s2048  update: median {b50:.3} ms  p90 {b90:.3} ms  max {bmax:.3} ms");
    println!(
        "s2048  rmax-state: median {bp50:.3} ms  model-bonus / rmax-state {:.2}",
        b50 / bp50
    );
    println!(
        "s2048  auto:   median {a50:.3} ms  p90 {a90:.3} ms  max {amax:.3} ms  ratio {:.2}  K learned {a_k} (planted 4)",
        a50 / b50
    );
    if let Some(path) = args.json {
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir)?;
        }
        std::fs::write(&path, serde_json::to_string_pretty(&out)?)?;
        println!("wrote {}", path.display());
    }
    Ok(())
}
