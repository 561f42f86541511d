//! `separability`: how many samples per state tell the terrains apart, on the continuous
//! body-frame relocation and on the 27-outcome RAM outcome (issue 13, item 1).
//!
//! ```text
//! cargo run --release -p sim --bin separability -- --json target/separability.json
//! ```

use clap::Parser;
use sim::config::SimConfig;
use sim::separability::{sample_terrains, SamplingPlan, SeparabilityReport};
use sim::terrain::TerrainType;
use std::path::PathBuf;
use std::time::Instant;

#[derive(Parser, Debug)]
#[command(
    about = "Measure how separable the terrain types are from the snake's relocations",
    long_about = "Measure how separable the terrain types are from the snake's relocations.\n\n\
        On a uniform map of each terrain, snakes start at random sub-cell positions (at least \
        1 m from the walls) and random headings, hold one random primitive, then the measured \
        one. Per (terrain, action, heading sector) it records the body-frame relocation \
        (Δforward, Δlateral, Δθ) and the 27-outcome RAM outcome, and reports for every pair \
        of terrains the Chernoff information C between 3-D Gaussian fits of the relocation \
        (full and diagonal covariance) and between the add-½ smoothed outcome histograms, \
        for the best single action and for a uniformly random action, with the implied \
        samples per state n = ln(1/δ)/C at δ = 0.05. Samples whose body touched a wall \
        are counted and dropped. Each terrain's split-half comparison gives the noise floor."
)]
struct Args {
    /// Simulation config (JSON); the built-in defaults (sim/config/snake.default.json)
    /// without one. Only its physics, grid and primitives are used: the layout is replaced
    /// by a uniform map of each terrain.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Samples per (terrain, action, heading sector), at least 2. The default takes about a
    /// minute in release on one core with the default config.
    #[arg(long, default_value_t = 128, value_parser = clap::value_parser!(u32).range(2..))]
    samples: u32,
    /// Seed of the starts and of the previous primitives.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Threads (one terrain at a time per thread; the numbers do not depend on it).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..))]
    threads: u32,
    /// Write the whole report as one JSON object to this file (atomically).
    #[arg(long)]
    json: Option<PathBuf>,
}

fn main() -> anyhow::Result<()> {
    keyexprs::runtime::init_logging("warn");
    let args = Args::parse();
    let cfg = SimConfig::load_or_default(args.config.as_deref())?;
    let plan = SamplingPlan {
        samples_per_key: args.samples as usize,
        seed: args.seed,
        threads: args.threads as usize,
    };
    let t0 = Instant::now();
    let samples = sample_terrains(&cfg, &TerrainType::ALL, &plan)?;
    let report = SeparabilityReport::new(&cfg, &plan, &samples);
    print!("{report}");
    println!(
        "sampled in {:.1} s on {} thread(s)",
        t0.elapsed().as_secs_f64(),
        plan.threads
    );
    if let Some(path) = &args.json {
        sim::render::write_atomically(path, serde_json::to_string_pretty(&report)?.as_bytes())?;
        println!("wrote {}", path.display());
    }
    Ok(())
}
