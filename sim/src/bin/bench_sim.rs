//! `bench-sim`: simulated seconds per wall second per core with 1, 8 and 32 snakes per world,
//! MDP transitions per second per core, and where the time of a step goes.
//!
//! ```text
//! cargo run --release -p sim --bin bench-sim -- --json target/bench/sim.json
//! ```
//!
//! Build with `--features rapier-profiler` to split the Rapier step into its stages
//! (without it those rows read 0 and all Rapier time is in "rapier other").

use agents::envs::snake::Pose2;
use agents::model::ActionId;
use clap::Parser;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sim::config::LayoutSource;
use sim::config::SimConfig;
use sim::mdp::MultiSnakeMdp;
use sim::snake::Drive;
use sim::terrain::Terrain;
use sim::world::SnakeWorld;
use sim::world::{step_worlds, StepProfile};
use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

#[derive(Parser, Debug)]
#[command(about = "Benchmark the snake physics and the snake MDP (single core unless --threads)")]
struct Args {
    /// Simulation config (JSON); defaults built in.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Scale every measured run's simulated time (1.0 takes about ten wall seconds).
    #[arg(long, default_value_t = 1.0)]
    scale: f64,
    /// Threads for the multi-world run (worlds of 8 snakes, one per thread).
    #[arg(long, default_value_t = 2)]
    threads: usize,
    /// Write the figures as one JSON object to this file.
    #[arg(long)]
    json: Option<PathBuf>,
}

/// A world of `n` snakes, snake `k` on the layout seeded by `k`, at a random pose.
fn world_of(cfg: &SimConfig, n: usize, rng: &mut ChaCha8Rng) -> anyhow::Result<SnakeWorld> {
    let mut w = SnakeWorld::new(cfg);
    for k in 0..n {
        let mut tc = cfg.terrain.clone();
        tc.layout = LayoutSource::Seeded {
            seed: k as u64,
            patches: 6,
        };
        let terrain = Arc::new(Terrain::from_config(&tc)?);
        let (wx, wy) = terrain.extent();
        let pose = Pose2 {
            x: rng.random_range(0.2..0.8) * wx,
            y: rng.random_range(0.2..0.8) * wy,
            theta: rng.random_range(-3.0..3.0),
        };
        w.add_snake(terrain, pose);
    }
    Ok(w)
}

/// Gives every snake a random primitive.
fn new_primitives(w: &mut SnakeWorld, cfg: &SimConfig, rng: &mut ChaCha8Rng) {
    let prims = &cfg.mdp.primitives;
    for k in 0..w.len() {
        let p = prims.primitives[rng.random_range(0..prims.len())];
        w.set_drive(
            k,
            Drive::Gait {
                gait: prims.gait,
                primitive: p,
            },
        );
    }
}

/// Runs one world for `seconds` of simulated time (primitives changing at every hold), and
/// returns the wall time.
fn time_world(w: &mut SnakeWorld, cfg: &SimConfig, seconds: f64, rng: &mut ChaCha8Rng) -> Duration {
    let hold = cfg.steps_per_primitive();
    let holds = (seconds / cfg.mdp.primitives.duration_s).ceil() as usize;
    let t0 = Instant::now();
    for _ in 0..holds {
        new_primitives(w, cfg, rng);
        w.run(hold);
    }
    t0.elapsed()
}

fn realtime_factor(cfg: &SimConfig, n: usize, seconds: f64) -> anyhow::Result<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(n as u64);
    let mut w = world_of(cfg, n, &mut rng)?;
    time_world(&mut w, cfg, 2.0, &mut rng);
    let sim_s = (seconds / cfg.mdp.primitives.duration_s).ceil() * cfg.mdp.primitives.duration_s;
    let wall = time_world(&mut w, cfg, seconds, &mut rng);
    Ok(n as f64 * sim_s / wall.as_secs_f64())
}

fn profile_one_snake(cfg: &SimConfig, seconds: f64) -> anyhow::Result<StepProfile> {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut w = world_of(cfg, 1, &mut rng)?;
    let mut profile = StepProfile::default();
    let hold = cfg.steps_per_primitive();
    for _ in 0..(seconds / cfg.mdp.primitives.duration_s).ceil() as usize {
        new_primitives(&mut w, cfg, &mut rng);
        for _ in 0..hold {
            w.step_profiled(&mut profile);
        }
    }
    Ok(profile)
}

fn multi_thread_per_core(cfg: &SimConfig, threads: usize, seconds: f64) -> anyhow::Result<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(77);
    let mut worlds = (0..threads)
        .map(|_| world_of(cfg, 8, &mut rng))
        .collect::<anyhow::Result<Vec<_>>>()?;
    for w in worlds.iter_mut() {
        new_primitives(w, cfg, &mut rng);
    }
    let steps = (seconds / cfg.dt_s).round() as usize;
    let t0 = Instant::now();
    step_worlds(&mut worlds, threads, steps);
    let wall = t0.elapsed().as_secs_f64();
    Ok((threads * 8) as f64 * steps as f64 * cfg.dt_s / wall / threads as f64)
}

/// Transitions per second of one 8-snake batch, and the fraction of saturated relocations.
fn mdp_rate(cfg: &SimConfig, n_steps: usize) -> anyhow::Result<(f64, f64)> {
    let mut batch = MultiSnakeMdp::new(cfg.clone(), 11, 8)?;
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let n_actions = cfg.mdp.primitives.len();
    let t0 = Instant::now();
    for _ in 0..n_steps {
        let a: Vec<ActionId> = (0..8)
            .map(|_| rng.random_range(0..n_actions) as ActionId)
            .collect();
        batch.step(&a);
    }
    let stats = batch.stats();
    let n = stats.transitions as f64;
    Ok((n / t0.elapsed().as_secs_f64(), stats.saturated as f64 / n))
}

fn main() -> anyhow::Result<()> {
    keyexprs::runtime::init_logging("warn");
    let args = Args::parse();
    let cfg = SimConfig::load_or_default(args.config.as_deref())?;
    let s = args.scale;
    println!(
        "snake: {} segments, dt = {:.5} s, {} solver iterations",
        4 * cfg.body.segments_per_link,
        cfg.dt_s,
        cfg.solver_iterations
    );
    let rf1 = realtime_factor(&cfg, 1, 600.0 * s)?;
    let rf8 = realtime_factor(&cfg, 8, 150.0 * s)?;
    let rf32 = realtime_factor(&cfg, 32, 40.0 * s)?;
    println!("realtime factor per core: 1 snake/world {rf1:.0}x, 8: {rf8:.0}x, 32: {rf32:.0}x");
    let threads = args.threads.max(1);
    let rf_mt = multi_thread_per_core(&cfg, threads, 60.0 * s)?;
    println!("{threads} threads x 1 world of 8 snakes: {rf_mt:.0}x per core");
    let (mdp, saturated) = mdp_rate(&cfg, (100.0 * s).ceil() as usize)?;
    println!(
        "MDP (8 snakes per world): {mdp:.0} transitions/s per core, {:.1}% saturated",
        100.0 * saturated
    );

    let p = profile_one_snake(&cfg, 120.0 * s)?;
    let total = (p.actuation_and_forces + p.rapier_step).as_secs_f64();
    let frac = |d: Duration| d.as_secs_f64() / total;
    let per_step_us = total / p.steps as f64 * 1e6;
    println!("where a one-snake step goes ({per_step_us:.2} us per step, profiled):");
    let rapier_other = p
        .rapier_step
        .saturating_sub(p.rapier_solver + p.rapier_islands + p.rapier_update + p.rapier_collision);
    let rows = [
        ("actuation, friction, walls (sim)", p.actuation_and_forces),
        ("rapier solver", p.rapier_solver),
        ("rapier islands/graph", p.rapier_islands),
        ("rapier body updates", p.rapier_update),
        ("rapier collision detection", p.rapier_collision),
        ("rapier other", rapier_other),
    ];
    for (name, d) in rows {
        println!("  {name:34} {:5.1}%", 100.0 * frac(d));
    }
    let breakdown: serde_json::Map<String, serde_json::Value> = rows
        .iter()
        .map(|(name, d)| (name.to_string(), serde_json::json!(frac(*d))))
        .collect();
    let json = serde_json::json!({
        "realtime_factor_per_core_1": rf1,
        "realtime_factor_per_core_8": rf8,
        "realtime_factor_per_core_32": rf32,
        "mdp_transitions_per_s_per_core": mdp,
        "mdp_saturated_fraction": saturated,
        "realtime_factor_per_core_multithread": rf_mt,
        "threads": threads,
        "dt_s": cfg.dt_s,
        "segments": 4 * cfg.body.segments_per_link,
        "solver_iterations": cfg.solver_iterations,
        "one_snake_step_us_profiled": per_step_us,
        "one_snake_time_fractions": breakdown,
    });
    if let Some(path) = &args.json {
        sim::render::write_atomically(path, serde_json::to_string_pretty(&json)?.as_bytes())?;
        println!("wrote {}", path.display());
    }
    Ok(())
}
