//! `snake-types`: does SC-Rmax learn the terrain map on the physics snake MDP? SC-Rmax told
//! `K` acts on its own policy with many snakes, on the default layout and two more, and its
//! cell map is scored against the terrain over time (issue 13, items 3-4).
//!
//! ```text
//! cargo run --release -p sim --bin snake-types -- --seeds 3 --json target/snake_types.json
//! ```

use agents::experiment::{bootstrap_ci, mean, median, resampled_mean};
use agents::learners::{Clusters, OutcomeLikelihood};
use clap::{Parser, ValueEnum};
use serde::Serialize;
use sim::config::SimConfig;
use sim::type_map::{layouts, run, SnakeLearner, TypeMapPlan, TypeMapRun};
use sim::world::map_jobs;
use std::fmt::Write as _;
use std::path::PathBuf;
use std::time::Instant;

/// Which type evidence to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Evidence {
    /// The continuous relocation under a Gaussian per type, heading and action.
    Gaussian,
    /// The 27-outcome counts (what the snake learner used before).
    Categorical,
    /// Both, on the same seeds.
    Both,
}

#[derive(Parser, Debug)]
#[command(
    about = "Score the terrain map SC-Rmax learns on the physics snake MDP",
    long_about = "Score the terrain map SC-Rmax learns on the physics snake MDP.\n\n\
        SC-Rmax (told K, or auto) acts on its own greedy policy with --snakes snakes in one Rapier world, \
        updating after every round. Every --eval-every transitions the learned cell map (one \
        latent type per cell, shared by its four headings) is scored against the terrain over \
        the cells with a terrain relocation: adjusted Rand index and one-to-one agreement. It \
        runs the config's seeded layout and two more seeds of it (or the config's own map), \
        and reports per layout and evidence the final scores' mean and median over seeds with \
        bootstrap intervals, and the samples until the ARI settles at 0.8 or more (censored \
        runs flagged). Policy and model-precision measures are snake-fig's."
)]
struct Args {
    /// Simulation config (JSON); the built-in defaults (sim/config/snake.default.json) without one.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Seeds per layout and evidence.
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u64).range(1..))]
    seeds: u64,
    /// Transitions per run.
    #[arg(long, default_value_t = 6000, value_parser = clap::value_parser!(u64).range(1..))]
    samples: u64,
    /// Snakes in the world.
    #[arg(long, default_value_t = 8, value_parser = clap::value_parser!(u64).range(1..=64))]
    snakes: u64,
    /// Score every this many transitions.
    #[arg(long, default_value_t = 400, value_parser = clap::value_parser!(u64).range(1..))]
    eval_every: u64,
    /// SC-Rmax's number of types: a number K (told), or `auto` (learned, the CRP mixture).
    #[arg(long, default_value = "4")]
    clusters: Clusters,
    /// Known-ness threshold m (the learner's default).
    #[arg(long, default_value_t = 10.0)]
    m: f64,
    /// Which type evidence to run.
    #[arg(long, value_enum, default_value_t = Evidence::Both)]
    evidence: Evidence,
    /// Threads (runs in parallel; each run's numbers do not depend on it).
    #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u32).range(1..))]
    threads: u32,
    /// Write the summary and every run as one JSON object to this file (atomically).
    #[arg(long)]
    json: Option<PathBuf>,
}

/// Final scores over seeds of one layout and evidence.
#[derive(Debug, Serialize)]
struct Cell {
    layout: String,
    evidence: &'static str,
    seeds: usize,
    final_ari_mean: f64,
    final_ari_median: f64,
    final_ari_ci95: Option<(f64, f64)>,
    final_agreement_mean: f64,
    final_agreement_median: f64,
    final_agreement_ci95: Option<(f64, f64)>,
    cells_seen_mean: f64,
    samples_to_map_median: Option<f64>,
    censored: usize,
}

#[derive(Debug, Serialize)]
struct Report {
    plan: TypeMapPlan,
    seconds: f64,
    summary: Vec<Cell>,
    runs: Vec<TypeMapRun>,
}

fn summarise(runs: &[TypeMapRun]) -> Vec<Cell> {
    let mut keys: Vec<(String, &'static str)> = runs
        .iter()
        .map(|r| (r.layout.clone(), r.likelihood))
        .collect();
    keys.dedup();
    keys.sort();
    keys.dedup();
    keys.into_iter()
        .map(|(layout, evidence)| {
            let group: Vec<&TypeMapRun> = runs
                .iter()
                .filter(|r| r.layout == layout && r.likelihood == evidence)
                .collect();
            let last =
                |f: fn(&TypeMapRun) -> f64| -> Vec<f64> { group.iter().map(|r| f(r)).collect() };
            let ari = last(|r| *r.ari.last().unwrap_or(&0.0));
            let agreement = last(|r| *r.agreement.last().unwrap_or(&0.0));
            let seen = last(|r| *r.cells_seen.last().unwrap_or(&0) as f64);
            // Censored runs count as never reaching it, so the median is finite only when
            // most runs reached it.
            let to_map: Vec<f64> = group
                .iter()
                .map(|r| r.samples_to_map.map_or(f64::INFINITY, |s| s as f64))
                .collect();
            let censored = to_map.iter().filter(|s| s.is_infinite()).count();
            let to_map_median = median(&to_map);
            Cell {
                seeds: group.len(),
                final_ari_mean: mean(&ari),
                final_ari_median: median(&ari),
                final_ari_ci95: bootstrap_ci(ari.len(), |i| resampled_mean(&ari, i)),
                final_agreement_mean: mean(&agreement),
                final_agreement_median: median(&agreement),
                final_agreement_ci95: bootstrap_ci(agreement.len(), |i| {
                    resampled_mean(&agreement, i)
                }),
                cells_seen_mean: mean(&seen),
                samples_to_map_median: to_map_median.is_finite().then_some(to_map_median),
                censored,
                layout,
                evidence,
            }
        })
        .collect()
}

fn main() -> anyhow::Result<()> {
    keyexprs::runtime::init_logging("warn");
    let args = Args::parse();
    anyhow::ensure!(args.m.is_finite() && args.m > 0.0, "--m must be positive");
    let cfg = SimConfig::load_or_default(args.config.as_deref())?;
    let plan = TypeMapPlan {
        samples: args.samples as usize,
        snakes: args.snakes as usize,
        eval_every: args.eval_every as usize,
        learner: SnakeLearner::ScRmax(args.clusters),
        m: args.m,
    };
    let evidence: Vec<OutcomeLikelihood> = match args.evidence {
        Evidence::Gaussian => vec![OutcomeLikelihood::snake()],
        Evidence::Categorical => vec![OutcomeLikelihood::Categorical],
        Evidence::Both => vec![OutcomeLikelihood::snake(), OutcomeLikelihood::Categorical],
    };
    let mut jobs = Vec::new();
    for (name, c) in layouts(&cfg) {
        for &l in &evidence {
            for seed in 0..args.seeds {
                jobs.push((name.clone(), c.clone(), l, seed));
            }
        }
    }
    let t0 = Instant::now();
    let runs: Vec<TypeMapRun> = map_jobs(&jobs, args.threads as usize, |(name, c, l, seed)| {
        let r = run(c, name, &plan, *l, *seed, None);
        if let Ok(r) = &r {
            eprintln!(
                "{} {} seed {}: {} types, ARI {:.2}, agreement {:.2} over {} cells; interior ARI {:.2} over {} cells; \
                 true laws classify {:.2} of the cells; log-likelihood of the true partition {:.0}, of the learner's {:.0}",
                r.layout,
                r.likelihood,
                r.seed,
                r.n_types.last().unwrap_or(&0),
                r.ari.last().unwrap_or(&0.0),
                r.agreement.last().unwrap_or(&0.0),
                r.cells_seen.last().unwrap_or(&0),
                r.interior_ari.last().unwrap_or(&0.0),
                r.interior_cells,
                r.true_laws.agreement,
                r.true_laws.log_likelihood,
                r.true_laws.learner_log_likelihood
            );
        }
        r
    })
    .into_iter()
    .collect::<anyhow::Result<_>>()?;
    let report = Report {
        plan,
        seconds: t0.elapsed().as_secs_f64(),
        summary: summarise(&runs),
        runs,
    };
    let mut text = String::new();
    writeln!(
        text,
        "{:<12} {:<12} {:>5} {:>18} {:>18} {:>6} {:>12} {:>8}",
        "layout",
        "evidence",
        "seeds",
        "ARI mean [95%]",
        "agree mean [95%]",
        "cells",
        "to ARI 0.8",
        "censored"
    )?;
    let ci = |c: Option<(f64, f64)>| c.map_or("-".to_owned(), |(a, b)| format!("[{a:.2},{b:.2}]"));
    for c in &report.summary {
        writeln!(
            text,
            "{:<12} {:<12} {:>5} {:>5.2} {:>12} {:>5.2} {:>12} {:>6.1} {:>12} {:>8}",
            c.layout,
            c.evidence,
            c.seeds,
            c.final_ari_mean,
            ci(c.final_ari_ci95),
            c.final_agreement_mean,
            ci(c.final_agreement_ci95),
            c.cells_seen_mean,
            c.samples_to_map_median
                .map_or("censored".into(), |s| format!("{s:.0}")),
            c.censored
        )?;
    }
    print!("{text}");
    println!(
        "{} runs in {:.0} s on {} thread(s); medians per layout: {}",
        report.runs.len(),
        report.seconds,
        args.threads,
        report
            .summary
            .iter()
            .map(|c| format!("{}/{} ARI {:.2}", c.layout, c.evidence, c.final_ari_median))
            .collect::<Vec<_>>()
            .join(", ")
    );
    if let Some(path) = &args.json {
        sim::render::write_atomically(path, serde_json::to_string_pretty(&report)?.as_bytes())?;
        println!("wrote {}", path.display());
    }
    Ok(())
}
