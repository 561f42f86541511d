//! `render`: an SVG of one snake-MDP rollout: the true terrain map with goals and hazards,
//! the body after every primitive (fading from old to new) and the centre-of-mass path, and,
//! given a CSV of learned types per cell, the learned type map beside the true one (drawn by
//! [`sim::render`]).
//!
//! ```text
//! cargo run --release -p sim --bin render -- --steps 40 --out target/render/rollout.svg
//! ```
//!
//! The learned-types CSV has one `x,y,type` line per cell (`type` a small integer; a header
//! line, cells left out and empty types are allowed, and those cells are drawn blank);
//! `snakectl render` writes one from a live learner.

use agents::model::ActionId;
use anyhow::{bail, Context};
use clap::Parser;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sim::config::SimConfig;
use sim::mdp::MultiSnakeMdp;
use sim::render::{parse_cells_csv, scene_svg, write_atomically, Scene};
use sim::terrain::Terrain;
use std::path::PathBuf;

#[derive(Parser, Debug)]
#[command(about = "Draw a snake-MDP rollout (and optionally a learned type map) as SVG")]
struct Args {
    /// Simulation config (JSON); defaults built in.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Seed of the snake's start jitter and sensor noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Number of primitives to run.
    #[arg(long, default_value_t = 30)]
    steps: usize,
    /// Comma-separated action indices, repeated cyclically; random actions when absent.
    #[arg(long)]
    actions: Option<String>,
    /// CSV of learned types per cell (`x,y,type`), drawn beside the true map.
    #[arg(long)]
    learned_types: Option<PathBuf>,
    /// Output SVG.
    #[arg(long, default_value = "target/render/rollout.svg")]
    out: PathBuf,
}

fn parse_actions(s: &str, n: usize) -> anyhow::Result<Vec<ActionId>> {
    let a: Vec<ActionId> = s
        .split(',')
        .map(|v| v.trim().parse::<ActionId>())
        .collect::<Result<_, _>>()
        .context("--actions: comma-separated integers")?;
    if a.is_empty() || a.iter().any(|&x| x as usize >= n) {
        bail!("--actions: indices must be in 0..{n}");
    }
    Ok(a)
}

fn main() -> anyhow::Result<()> {
    keyexprs::runtime::init_logging("warn");
    let args = Args::parse();
    let cfg = SimConfig::load_or_default(args.config.as_deref())?;
    let terrain = Terrain::from_config(&cfg.terrain)?;
    let n_actions = cfg.mdp.primitives.len();
    let fixed = args
        .actions
        .as_deref()
        .map(|s| parse_actions(s, n_actions))
        .transpose()?;
    let learned = match &args.learned_types {
        Some(p) => {
            let text = std::fs::read_to_string(p).with_context(|| format!("reading {p:?}"))?;
            Some(
                parse_cells_csv(&text, terrain.nx(), terrain.ny())
                    .with_context(|| format!("{p:?}"))?,
            )
        }
        None => None,
    };

    // The rollout: the body after every primitive.
    let mut batch = MultiSnakeMdp::new(cfg.clone(), args.seed, 1)?;
    let mut rng = ChaCha8Rng::seed_from_u64(args.seed);
    let body_of = |b: &MultiSnakeMdp| b.world().snake(0).centre_line(b.world().physics());
    let mut bodies = vec![body_of(&batch)];
    let mut episodes = 0;
    for t in 0..args.steps {
        let a = match &fixed {
            Some(list) => list[t % list.len()],
            None => rng.random_range(0..n_actions) as ActionId,
        };
        episodes += batch.step(&[a])[0].done as usize;
        bodies.push(body_of(&batch));
    }

    let scene = Scene {
        terrain: &terrain,
        mdp: &cfg.mdp,
        caption: format!(
            "true terrain: carpet, sand, smooth, slope; {} primitives",
            args.steps
        ),
        bodies: &bodies,
        learned: learned.as_deref().map(|c| (c, "learned types".to_owned())),
    };
    write_atomically(&args.out, scene_svg(&scene)?.as_bytes())?;
    println!(
        "wrote {} ({} primitives, {} episodes ended at a goal)",
        args.out.display(),
        args.steps,
        episodes
    );
    Ok(())
}
