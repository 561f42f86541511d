//! Reproduces the paper's Fig. 3: cumulative reward of Rmax, SC-Rmax and the known-type
//! oracle on the 16x16 grid, and the samples each needs to reach model precision and the
//! optimal policy. Writes `fig3.csv`, `fig3.svg` and `fig3.json` into `--out`.
//! `--clusters auto` runs SC-Rmax learning its number of types; `--k-sweep` runs the
//! experiment of [`k_sweep`] instead.

use agents::envs::GridConfig;
use agents::experiment::BOOTSTRAP_RESAMPLES;
use agents::experiment::{censored_measure, paired_ratio, RunTrace};
use agents::experiment::{run_generative, Allocation, GenerativeTrace};
use agents::experiment::{AMBIGUOUS_BUDGET, CONFIRM_EVALUATIONS, WARM_ROUNDS};
use agents::learners::OutcomeLikelihood;
use agents::learners::{l1_known_threshold, KNOWN_DELTA, KNOWN_EPSILON};
use agents::learners::{Clusters, ExplorationMode, LearnerKind, LearnerParams};
use agents::planning::ValueIteration;
use clap::parser::ValueSource;
use clap::{CommandFactory, FromArgMatches, Parser};
use serde_json::{json, Value};
use std::path::PathBuf;

#[path = "fig3/curves.rs"]
mod curves;
#[path = "fig3/jobs.rs"]
mod jobs;
#[path = "fig3/k_sweep.rs"]
mod k_sweep;

use curves::{draw_svg, write_csv};
use jobs::{run_config, run_jobs, run_parallel, Job};

/// Reproduce the paper's Fig. 3 (SC-Rmax vs Rmax vs the known-type oracle on the 16x16 grid).
#[derive(Parser, Debug)]
#[command(version, about, long_about = None)]
struct Args {
    /// Number of seeds (each seed fixes a layout, the noise and SC-Rmax's initialisation;
    /// with --k-sweep the default is that of the sweep, 10).
    #[arg(long, default_value_t = 10)]
    seeds: u64,
    /// The first seed: the runs use seeds first-seed to first-seed + seeds - 1. Pick
    /// parameters on other seeds than those a result is reported on.
    #[arg(long, default_value_t = 0)]
    first_seed: u64,
    /// Steps (samples) per run: long enough by default for every learner to reach both
    /// thresholds (100000; with --k-sweep 60000).
    #[arg(long, default_value_t = 100_000)]
    steps: usize,
    /// Output folder.
    #[arg(long, default_value = "target/fig3")]
    out: PathBuf,
    /// Number of terrain types in the grid (and SC-Rmax's K unless --clusters says otherwise).
    #[arg(long, default_value_t = 3)]
    types: usize,
    /// SC-Rmax's number of types: a number, or `auto` to learn it (CRP mixture). Default: --types.
    #[arg(long)]
    clusters: Option<Clusters>,
    /// How SC-Rmax explores: `model-bonus` (every pair on the learned model, with a bonus
    /// where the type or the type-action model is unfinished) or `rmax-state` (the paper's
    /// fictitious R_max state). Rmax and the oracle are the standard algorithms either way.
    #[arg(long, default_value_t = ExplorationMode::ModelBonus)]
    exploration: ExplorationMode,
    /// `auto` without the coherence probe (Eq. B3): its policy settles thousands of samples
    /// sooner, but two close terrains may stay one type (docs/exploration.md). Told K never
    /// probes.
    #[arg(long)]
    no_probe: bool,
    /// Run the K-sweep instead: grids with --k-values true types, learners not told, comparing
    /// auto, K = true, K too small, K too large, Rmax and the oracle. Writes k_sweep.{json,csv,svg}.
    #[arg(long)]
    k_sweep: bool,
    /// The true numbers of types of the K-sweep.
    #[arg(long, value_delimiter = ',', default_values_t = [2, 3, 5, 8])]
    k_values: Vec<usize>,
    /// L1 accuracy that defines known-ness; with --delta it sets m (Weissman et al. 2003).
    #[arg(long, default_value_t = KNOWN_EPSILON)]
    known_epsilon: f64,
    /// Failure probability of the known-ness bound.
    #[arg(long, default_value_t = KNOWN_DELTA)]
    delta: f64,
    /// Override m directly (visits per state-action, or effective visits per type-action).
    #[arg(long)]
    m: Option<f64>,
    /// Model precision threshold: mean L1 error of P(.|s,a) over all open state-actions.
    #[arg(long, default_value_t = 0.2)]
    epsilon_model: f64,
    /// Policy threshold, relative: V*(start) - V^pi(start) <= epsilon_policy * V*(start).
    #[arg(long, default_value_t = 0.1)]
    epsilon_policy: f64,
    /// Evaluate model error and policy value every this many steps.
    #[arg(long, default_value_t = 50)]
    eval_every: usize,
    /// Write a CSV row every this many steps.
    #[arg(long, default_value_t = 100)]
    csv_every: usize,
    /// Worker threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let matches = Args::command().get_matches();
    let mut args = Args::from_arg_matches(&matches)?;
    let defaulted = |id: &str| matches.value_source(id) == Some(ValueSource::DefaultValue);
    if args.k_sweep && defaulted("steps") {
        args.steps = k_sweep::STEPS;
    }
    if args.k_sweep && defaulted("seeds") {
        args.seeds = k_sweep::SEEDS;
    }
    if args.seeds == 0 || args.steps == 0 || args.eval_every == 0 || args.csv_every == 0 {
        return Err("--seeds, --steps, --eval-every and --csv-every must be positive".into());
    }
    if args.first_seed.checked_add(args.seeds).is_none() {
        return Err("--first-seed + --seeds overflows a 64-bit seed".into());
    }
    let m = args
        .m
        .unwrap_or_else(|| l1_known_threshold(5, args.known_epsilon, args.delta));
    if args.k_sweep {
        return k_sweep::run(&args, m);
    }
    let params = LearnerParams {
        m,
        n_types: args.types,
        seed: 0,
        exploration: args.exploration,
        likelihood: OutcomeLikelihood::Categorical,
        probe: !args.no_probe,
        vi: VI,
    };
    let (sc_kind, sc_params) = args
        .clusters
        .unwrap_or(Clusters::Fixed(args.types))
        .sc_rmax(params);
    let kinds = [LearnerKind::Rmax, sc_kind, LearnerKind::Oracle];
    std::fs::create_dir_all(&args.out)?;

    let args = &args;
    let jobs: Vec<Job> = args
        .seed_range()
        .flat_map(|seed| {
            kinds.into_iter().map(move |kind| Job {
                kind,
                grid: GridConfig {
                    seed,
                    n_types: args.types,
                    ..GridConfig::default()
                },
                run: run_config(args, LearnerParams { seed, ..sc_params }),
            })
        })
        .collect();
    let traces = run_jobs(&jobs, args, &format!("{} runs, m = {m}", jobs.len()))?;
    // Per seed, both allocations; the bar counts finished runs, since a generative run stops
    // once precision is confirmed.
    let n_generative = ALLOCATIONS.len() * args.seeds as usize;
    let generative: Vec<GenerativeTrace> = run_parallel(
        n_generative,
        n_generative,
        args,
        &format!("{} on the generative model", sc_kind.name()),
        |i, progress| {
            let seed = args.first_seed as usize + i / ALLOCATIONS.len();
            let allocation = ALLOCATIONS[i % ALLOCATIONS.len()].1;
            let grid = GridConfig {
                seed: seed as u64,
                n_types: args.types,
                ..GridConfig::default()
            };
            let params = LearnerParams {
                seed: seed as u64,
                ..sc_params
            };
            let trace = run_generative(sc_kind, grid, &run_config(args, params), allocation)
                .map_err(|e| format!("{} seed {seed}: {e}", sc_kind.name()))?;
            progress(1);
            Ok(trace)
        },
    )?;
    let groups: Vec<Vec<&RunTrace>> = kinds
        .iter()
        .map(|&k| traces.iter().filter(|t| t.learner == k).collect())
        .collect();

    write_csv(
        &args.out.join("fig3.csv"),
        &kinds,
        &groups,
        args.steps,
        args.csv_every,
    )?;
    draw_svg(
        &args.out.join("fig3.svg"),
        &kinds,
        &groups,
        args.steps,
        args.csv_every,
    )?;
    let summary = summarise(args, m, &kinds, &groups, &generative);
    std::fs::write(
        args.out.join("fig3.json"),
        serde_json::to_string_pretty(&summary)?,
    )?;
    for k in kinds {
        let l = &summary["learners"][k.name()];
        println!(
            "{:>16}: model precision {}",
            k.name(),
            measure_line(&l["samples_to_model_precision"])
        );
        let policy = measure_line(&l["samples_to_policy"]);
        println!("{:>16}  policy          {policy}", "");
    }
    for key in ["ratio_rmax_over_sc_rmax", "ratio_sc_rmax_over_oracle"] {
        for what in ["samples_to_model_precision", "samples_to_policy"] {
            println!("{key} {what}: {}", ratio_line(&summary[key][what]));
        }
    }
    for (name, _) in ALLOCATIONS {
        let g = &summary["sc_rmax_generative"][name];
        println!(
            "{:>16}: model precision {}  (generative model, {name})",
            sc_kind.name(),
            measure_line(&g["samples_to_model_precision"])
        );
        for key in ["over_oracle", "exploring_over_it"] {
            println!("  {key}: {}", ratio_line(&g[key]));
        }
    }
    println!("wrote {}", args.out.display());
    Ok(())
}

/// A [`measure`] for the console: mean, interval, median, censored runs.
fn measure_line(v: &Value) -> String {
    format!(
        "mean {:>8.0} {} median {:>8.0} censored {}",
        v["mean"].as_f64().unwrap_or(f64::NAN),
        interval(&v["mean_ci95"], 0),
        v["median"].as_f64().unwrap_or(f64::NAN),
        v["censored_runs"],
    )
}

/// A [`ratio`] for the console: mean ratio, interval, bound, ratio of medians.
fn ratio_line(r: &Value) -> String {
    format!(
        "{:.2} {} ({} bound), medians {:.2}",
        r["mean_ratio"].as_f64().unwrap_or(f64::NAN),
        interval(&r["mean_ratio_ci95"], 2),
        r["bound"].as_str().unwrap_or("?"),
        r["median_ratio"].as_f64().unwrap_or(f64::NAN),
    )
}

/// `[lo, hi]` of a JSON interval, for the console.
fn interval(v: &Value, digits: usize) -> String {
    match (v[0].as_f64(), v[1].as_f64()) {
        (Some(lo), Some(hi)) => format!("[{lo:.digits$}, {hi:.digits$}]"),
        _ => "[-]".into(),
    }
}

impl Args {
    /// The seeds the runs use: `first_seed .. first_seed + seeds`.
    fn seed_range(&self) -> std::ops::Range<u64> {
        self.first_seed..self.first_seed + self.seeds
    }
}

/// The generative model's allocations, by their names in `fig3.json`.
const ALLOCATIONS: [(&str, Allocation); 2] = [
    ("uniform", Allocation::Uniform),
    ("most_ambiguous", Allocation::MostAmbiguous),
];

/// Planning stopping rule of every run.
const VI: ValueIteration = ValueIteration {
    tolerance: 1e-4,
    max_sweeps: 10_000,
};

/// Per-seed values with censoring: a run that never settles counts as `steps` and is flagged,
/// so the mean, the median and the interval are lower bounds when any run is censored.
fn measure(runs: &[&RunTrace], steps: usize, pick: fn(&RunTrace) -> Option<usize>) -> Value {
    let picked: Vec<Option<usize>> = runs.iter().map(|t| pick(t)).collect();
    censored_measure(&picked, steps)
}

fn summarise(
    args: &Args,
    m: f64,
    kinds: &[LearnerKind],
    groups: &[Vec<&RunTrace>],
    generative_runs: &[GenerativeTrace],
) -> Value {
    let mut learners = serde_json::Map::new();
    for (k, runs) in kinds.iter().zip(groups) {
        learners.insert(
            k.name().into(),
            json!({
                "samples_to_model_precision": measure(runs, args.steps, |t| t.samples_to_model_precision),
                "samples_to_policy": measure(runs, args.steps, |t| t.samples_to_policy),
                "final_cumulative_reward_mean": runs.iter().map(|t| t.cumulative_reward[args.steps - 1]).sum::<f64>() / runs.len() as f64,
                "final_model_error_mean": runs.iter().filter_map(|t| t.model_error.last()).sum::<f64>() / runs.len() as f64,
                "final_type_ari_per_seed": runs.iter().map(|t| t.final_type_ari).collect::<Vec<_>>(),
                "final_n_types_per_seed": runs.iter().map(|t| t.final_n_types).collect::<Vec<_>>(),
                "consecutive_type_ari_min": runs.iter().map(|t| t.type_stability.min_ari).fold(1.0, f64::min),
            }),
        );
    }
    let both = |a: &str, b: &str| {
        json!({
            "samples_to_model_precision": paired_ratio(&learners[a]["samples_to_model_precision"], &learners[b]["samples_to_model_precision"]),
            "samples_to_policy": paired_ratio(&learners[a]["samples_to_policy"], &learners[b]["samples_to_policy"]),
        })
    };
    let sc = kinds[1].name();
    let over = |a: &Value, b: &Value| {
        paired_ratio(
            &a["samples_to_model_precision"],
            &b["samples_to_model_precision"],
        )
    };
    let mut generative = serde_json::Map::new();
    for (j, (name, _)) in ALLOCATIONS.iter().enumerate() {
        let picked: Vec<Option<usize>> = generative_runs
            .iter()
            .skip(j)
            .step_by(ALLOCATIONS.len())
            .map(|t| t.samples_to_model_precision)
            .collect();
        let measured = json!({
            "samples_to_model_precision": censored_measure(&picked, args.steps),
        });
        let row = json!({
            "samples_to_model_precision": measured["samples_to_model_precision"],
            "over_oracle": over(&measured, &learners["ram_rmax_oracle"]),
            "exploring_over_it": over(&learners[sc], &measured),
        });
        generative.insert((*name).into(), row);
    }
    generative.insert("what".into(), json!(format!(
        "{sc} fed by the generative model, no sample spent travelling: `uniform` samples every open state in turn; `most_ambiguous` does {WARM_ROUNDS} such rounds, then always the state under {AMBIGUOUS_BUDGET} samples with the lowest min(conf, 1 - nov). A run stops once the error stayed within the threshold for {CONFIRM_EVALUATIONS} evaluations"
    )));
    json!({
        "environment": format!("grid 16x16, {} terrain types, 4 actions, 5 outcomes", args.types),
        "seeds": args.seeds,
        "first_seed": args.first_seed,
        "steps": args.steps,
        "m": m,
        "m_from": format!("L1 bound, epsilon {} delta {} (unless --m)", args.known_epsilon, args.delta),
        "gamma": GridConfig::default().gamma,
        "epsilon_model": args.epsilon_model,
        "epsilon_model_means": "mean over open, non-terminal state-actions of sum_s' |P_hat(s'|s,a) - P(s'|s,a)|",
        "epsilon_policy": args.epsilon_policy,
        "epsilon_policy_means": "V*(start) - V^pi(start) <= epsilon_policy * V*(start), pi = the learner's greedy policy, V by exact evaluation on the true model",
        "threshold_rule": "first evaluation after which the measure stays within the threshold to the end of the run; censored at `steps` if never",
        "eval_every": args.eval_every,
        "sc_rmax_exploration": args.exploration.name(),
        "auto_probes": !args.no_probe,
        "intervals": format!("percentile bootstrap over seeds, {BOOTSTRAP_RESAMPLES} resamples; ratios resample the same seeds for both sides"),
        "learners": learners,
        "sc_rmax_learner": kinds[1].name(),
        "ratio_rmax_over_sc_rmax": both("rmax", kinds[1].name()),
        "ratio_sc_rmax_over_oracle": both(kinds[1].name(), "ram_rmax_oracle"),
        "sc_rmax_generative": generative,
    })
}
