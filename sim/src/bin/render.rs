//! `render`: an SVG of one snake-MDP rollout: the true terrain map with goals and hazards,
//! the body after every primitive (fading from old to new) and the centre-of-mass path, and,
//! given a CSV of learned types per cell, the learned type map beside the true one.
//!
//! ```text
//! cargo run --release -p sim --bin render -- --steps 40 --out target/render/rollout.svg
//! ```
//!
//! The learned-types CSV has one `x,y,type` line per cell (`type` a small integer; a header
//! line and cells left out are allowed, unlisted cells are drawn blank).

use agents::ActionId;
use anyhow::{bail, Context};
use clap::Parser;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sim::{SimConfig, SnakeBatch, Terrain, TerrainType};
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

fn terrain_color(t: TerrainType) -> RGBColor {
    match t {
        TerrainType::Carpet => RGBColor(200, 170, 140),
        TerrainType::Sand => RGBColor(240, 220, 130),
        TerrainType::Smooth => RGBColor(190, 225, 245),
        TerrainType::Slope => RGBColor(170, 210, 160),
    }
}

fn learned_color(k: usize) -> RGBColor {
    const PALETTE: [RGBColor; 8] = [
        RGBColor(141, 211, 199),
        RGBColor(255, 255, 179),
        RGBColor(190, 186, 218),
        RGBColor(251, 128, 114),
        RGBColor(128, 177, 211),
        RGBColor(253, 180, 98),
        RGBColor(179, 222, 105),
        RGBColor(252, 205, 229),
    ];
    PALETTE[k % PALETTE.len()]
}

/// Parses `x,y,type` lines into a `ny x nx` grid.
fn read_learned(path: &PathBuf, nx: usize, ny: usize) -> anyhow::Result<Vec<Option<usize>>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {path:?}"))?;
    let mut grid = vec![None; nx * ny];
    for (i, line) in text.lines().enumerate() {
        let f: Vec<&str> = line.split(',').map(str::trim).collect();
        if line.trim().is_empty() || (i == 0 && f[0].parse::<usize>().is_err()) {
            continue;
        }
        let parsed: Result<Vec<usize>, _> = f.iter().map(|v| v.parse::<usize>()).collect();
        match parsed.as_deref() {
            Ok([x, y, k]) if *x < nx && *y < ny => grid[y * nx + x] = Some(*k),
            _ => bail!("{path:?} line {}: expected x,y,type inside the grid", i + 1),
        }
    }
    Ok(grid)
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

type Area<'a> = DrawingArea<SVGBackend<'a>, plotters::coord::Shift>;

/// Draws the cells of a map panel, each coloured by `color(cx, cy)`, and returns the chart.
fn map_panel<'a, 'b>(
    area: &'a Area<'b>,
    title: &str,
    terrain: &Terrain,
    color: impl Fn(usize, usize) -> RGBColor,
) -> anyhow::Result<ChartContext<'a, SVGBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>> {
    let (w, h) = terrain.extent();
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 18))
        .margin(10)
        .x_label_area_size(25)
        .y_label_area_size(30)
        .build_cartesian_2d(0.0..w, 0.0..h)?;
    chart.configure_mesh().disable_mesh().draw()?;
    let c = terrain.cell_m();
    for cy in 0..terrain.ny() {
        for cx in 0..terrain.nx() {
            let (x0, y0) = (cx as f64 * c, cy as f64 * c);
            chart.draw_series(std::iter::once(Rectangle::new(
                [(x0, y0), (x0 + c, y0 + c)],
                color(cx, cy).filled(),
            )))?;
        }
    }
    Ok(chart)
}

fn main() -> anyhow::Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::from_default_env())
        .init();
    let args = Args::parse();
    let cfg = match &args.config {
        Some(p) => SimConfig::load(p)?,
        None => SimConfig::default(),
    };
    let terrain = Terrain::from_config(&cfg.terrain)?;
    let n_actions = cfg.mdp.primitives.len();
    let fixed = args
        .actions
        .as_deref()
        .map(|s| parse_actions(s, n_actions))
        .transpose()?;
    let learned = args
        .learned_types
        .as_ref()
        .map(|p| read_learned(p, terrain.nx(), terrain.ny()))
        .transpose()?;

    // The rollout: the body after every primitive, and the centre-of-mass path.
    let mut batch = SnakeBatch::new(cfg.clone(), args.seed, 1)?;
    let mut rng = ChaCha8Rng::seed_from_u64(args.seed);
    let body_of = |b: &SnakeBatch| b.world().snake(0).centre_line(b.world().physics());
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

    if let Some(dir) = args.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)?;
    }
    let width = if learned.is_some() { 1200 } else { 620 };
    let root = SVGBackend::new(&args.out, (width, 640)).into_drawing_area();
    root.fill(&WHITE)?;
    let panels = if learned.is_some() {
        let (l, r) = root.split_horizontally(width / 2);
        vec![l, r]
    } else {
        vec![root.clone()]
    };
    let title = format!(
        "true terrain: carpet, sand, smooth, slope; {} primitives",
        args.steps
    );
    let mut chart = map_panel(&panels[0], &title, &terrain, |x, y| {
        terrain_color(terrain.type_at(x, y))
    })?;
    let c = terrain.cell_m();
    let mark = |cells: &[[usize; 2]]| -> Vec<Circle<(f64, f64), i32>> {
        cells
            .iter()
            .map(|&[x, y]| Circle::new(((x as f64 + 0.5) * c, (y as f64 + 0.5) * c), 8, BLACK))
            .collect()
    };
    chart.draw_series(
        mark(&cfg.mdp.goals)
            .into_iter()
            .map(|m| m.into_dyn())
            .chain(cfg.mdp.hazards.iter().map(|&[x, y]| {
                Cross::new(((x as f64 + 0.5) * c, (y as f64 + 0.5) * c), 8, RED).into_dyn()
            })),
    )?;
    let n = bodies.len().max(2) as f64;
    for (i, body) in bodies.iter().enumerate() {
        let shade = (200.0 * (1.0 - i as f64 / (n - 1.0))) as u8;
        let colour = RGBColor(shade, shade, 255);
        chart.draw_series(LineSeries::new(
            body.iter().map(|p| (p[0], p[1])),
            colour.stroke_width(3),
        ))?;
    }
    let com: Vec<(f64, f64)> = bodies
        .iter()
        .map(|b| {
            let k = b.len() as f64;
            let s = b.iter().fold((0.0, 0.0), |a, p| (a.0 + p[0], a.1 + p[1]));
            (s.0 / k, s.1 / k)
        })
        .collect();
    chart.draw_series(LineSeries::new(com, BLACK.stroke_width(1)))?;

    if let Some(grid) = &learned {
        map_panel(&panels[1], "learned types", &terrain, |x, y| {
            grid[y * terrain.nx() + x].map_or(WHITE, learned_color)
        })?;
    }
    root.present()?;
    println!(
        "wrote {} ({} primitives, {} episodes ended at a goal)",
        args.out.display(),
        args.steps,
        episodes
    );
    Ok(())
}
