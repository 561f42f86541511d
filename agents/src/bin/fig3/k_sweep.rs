//! `fig3 --k-sweep`: how much does knowing the number of terrain types matter?
//!
//! Grids with `K*` true types (default 2, 3, 5, 8; the first `K*` of `agents::envs::TERRAINS`)
//! and six learners that are not told `K*`: SC-Rmax learning `K` (`auto`), SC-Rmax told the
//! true `K*`, told too few (`K* - 1`, at least 1) and too many (`2 K*`), Rmax and the
//! known-type oracle. Writes `k_sweep.json` (per case and learner, samples to model precision
//! and to the policy, the final model error, the recovered `K`, clustering stability, and the
//! bars), `k_sweep.csv` (one row per run) and `k_sweep.svg` (samples to model precision
//! against `K*`).
//!
//! A wrong `K` can cost in three ways, and the bar counts any: it reaches model precision
//! later (too many types split the data; too few cannot separate what differs), it reaches
//! the policy later, or it settles on a model that stays wrong. The second is what too few types do when the two
//! types they merge are close: the merged law's error on those states is below the precision
//! threshold on average over all states, so the threshold is crossed early, but it never
//! goes away. The final model error (mean over the last [`FINAL_EVALS`] evaluations) shows it.

use super::jobs::{run_config, run_jobs, Job};
use super::{measure, Args, VI};
use agents::envs::GridConfig;
use agents::experiment::{draw_legend, labelled_line, RunTrace};
use agents::learners::OutcomeLikelihood;
use agents::learners::{Clusters, LearnerKind, LearnerParams};
use plotters::prelude::*;
use serde_json::{json, Value};
use std::path::Path;

/// Default steps of the sweep: Rmax, the slowest learner, settles by about 45,000 samples.
pub const STEPS: usize = 60_000;
/// Default seeds of the sweep.
pub const SEEDS: u64 = 10;

/// The learners compared in every case.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Arm {
    Auto,
    TrueK,
    TooFew,
    TooMany,
    Rmax,
    Oracle,
}

impl Arm {
    const ALL: [Arm; 6] = [
        Arm::Auto,
        Arm::TrueK,
        Arm::TooFew,
        Arm::TooMany,
        Arm::Rmax,
        Arm::Oracle,
    ];

    fn label(self) -> &'static str {
        match self {
            Arm::Auto => "auto",
            Arm::TrueK => "k_true",
            Arm::TooFew => "k_too_small",
            Arm::TooMany => "k_too_large",
            Arm::Rmax => "rmax",
            Arm::Oracle => "oracle",
        }
    }

    /// How the arm's SC-Rmax gets `K`, or the learner of an arm without clustering.
    fn learner(self, true_k: usize) -> Result<Clusters, LearnerKind> {
        match self {
            Arm::Auto => Ok(Clusters::Auto),
            Arm::TrueK => Ok(Clusters::Fixed(true_k)),
            Arm::TooFew => Ok(Clusters::Fixed(true_k.saturating_sub(1).max(1))),
            Arm::TooMany => Ok(Clusters::Fixed(2 * true_k)),
            Arm::Rmax => Err(LearnerKind::Rmax),
            Arm::Oracle => Err(LearnerKind::Oracle),
        }
    }
}

/// Runs the sweep and writes its three files into `--out`.
pub fn run(args: &Args, m: f64) -> Result<(), Box<dyn std::error::Error>> {
    if args.k_values.iter().any(|&k| !(1..=8).contains(&k)) {
        return Err("--k-values must lie in 1..=8 (the grid has 8 terrains)".into());
    }
    std::fs::create_dir_all(&args.out)?;
    let mut jobs = Vec::new();
    let mut labels = Vec::new();
    for &true_k in &args.k_values {
        for seed in args.seed_range() {
            for arm in Arm::ALL {
                let base = LearnerParams {
                    m,
                    n_types: true_k,
                    seed,
                    exploration: args.exploration,
                    likelihood: OutcomeLikelihood::Categorical,
                    probe: !args.no_probe,
                    vi: VI,
                };
                let clusters = arm.learner(true_k).ok();
                let (kind, params) = match arm.learner(true_k) {
                    Ok(c) => c.sc_rmax(base),
                    Err(kind) => (kind, base),
                };
                jobs.push(Job {
                    kind,
                    grid: GridConfig {
                        seed,
                        n_types: true_k,
                        ..GridConfig::default()
                    },
                    run: run_config(args, params),
                });
                labels.push((true_k, arm, clusters));
            }
        }
    }
    let traces = run_jobs(
        &jobs,
        args,
        &format!("k-sweep: {} runs, m = {m}", jobs.len()),
    )?;
    let runs: Vec<(usize, Arm, Option<Clusters>, &RunTrace)> = labels
        .iter()
        .zip(&traces)
        .map(|(&(k, arm, c), t)| (k, arm, c, t))
        .collect();
    write_csv(&args.out.join("k_sweep.csv"), &runs, args)?;
    let summary = summarise(args, m, &runs);
    draw_svg(&args.out.join("k_sweep.svg"), args, &summary)?;
    std::fs::write(
        args.out.join("k_sweep.json"),
        serde_json::to_string_pretty(&summary)?,
    )?;
    for case in summary["cases"].as_array().into_iter().flatten() {
        let line: Vec<String> = Arm::ALL
            .iter()
            .map(|a| {
                let x = &case["learners"][a.label()]["samples_to_model_precision"]["mean"];
                format!("{} {:.0}", a.label(), x.as_f64().unwrap_or(f64::NAN))
            })
            .collect();
        println!(
            "K* = {}: {}  | auto/k_true {:.3}; policy over k_true: auto {:.2}, too small {:.2}, too large {:.2}; final model error over k_true: too small {:.2}, too large {:.2}; recovered K* on {}/{} seeds",
            case["true_k"],
            line.join(", "),
            case["auto_over_k_true"].as_f64().unwrap_or(f64::NAN),
            case["auto_policy_over_k_true"].as_f64().unwrap_or(f64::NAN),
            case["k_too_small_policy_over_k_true"].as_f64().unwrap_or(f64::NAN),
            case["k_too_large_policy_over_k_true"].as_f64().unwrap_or(f64::NAN),
            case["k_too_small_final_error_over_k_true"].as_f64().unwrap_or(f64::NAN),
            case["k_too_large_final_error_over_k_true"].as_f64().unwrap_or(f64::NAN),
            case["learners"]["auto"]["recovered_true_k_seeds"],
            args.seeds
        );
    }
    println!("bars: {}", serde_json::to_string_pretty(&summary["bars"])?);
    println!("wrote {}", args.out.display());
    Ok(())
}

type Run<'a> = (usize, Arm, Option<Clusters>, &'a RunTrace);

fn write_csv(path: &Path, runs: &[Run], args: &Args) -> std::io::Result<()> {
    let steps = args.steps;
    let mut out = String::from(
        "true_k,arm,learner,clusters,seed,samples_to_model_precision,model_censored,samples_to_policy,policy_censored,final_model_error,final_n_types,final_type_ari,min_consecutive_ari,mean_consecutive_ari\n",
    );
    let mut seed = std::collections::HashMap::new();
    for &(k, arm, clusters, t) in runs {
        let s = seed.entry((k, arm.label())).or_insert(args.first_seed);
        out.push_str(&format!(
            "{k},{},{},{},{s},{},{},{},{},{:.5},{},{:.4},{:.4},{:.6}\n",
            arm.label(),
            t.learner.name(),
            clusters.map_or("-".to_string(), |c| c.to_string()),
            t.samples_to_model_precision.unwrap_or(steps),
            t.samples_to_model_precision.is_none(),
            t.samples_to_policy.unwrap_or(steps),
            t.samples_to_policy.is_none(),
            final_model_error(t),
            t.final_n_types,
            t.final_type_ari,
            t.type_stability.min_ari,
            t.type_stability.mean_ari,
        ));
        *s += 1;
    }
    std::fs::write(path, out)
}

/// Evaluations averaged into the final model error.
const FINAL_EVALS: usize = 5;

/// Mean L1 model error over the run's last [`FINAL_EVALS`] evaluations.
fn final_model_error(t: &RunTrace) -> f64 {
    let tail = &t.model_error[t.model_error.len().saturating_sub(FINAL_EVALS)..];
    mean(tail.iter().copied())
}

fn mean(xs: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = xs.fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    s / n.max(1) as f64
}

fn summarise(args: &Args, m: f64, runs: &[Run]) -> Value {
    let mut cases = Vec::new();
    let (mut within, mut worse, mut recovered) = (true, true, true);
    for &true_k in &args.k_values {
        let mut learners = serde_json::Map::new();
        for arm in Arm::ALL {
            let group: Vec<&RunTrace> = runs
                .iter()
                .filter(|r| r.0 == true_k && r.1 == arm)
                .map(|r| r.3)
                .collect();
            let clusters = runs
                .iter()
                .find(|r| r.0 == true_k && r.1 == arm)
                .and_then(|r| r.2);
            let n_types: Vec<usize> = group.iter().map(|t| t.final_n_types).collect();
            learners.insert(
                arm.label().into(),
                json!({
                    "learner": group.first().map(|t| t.learner.name()),
                    "clusters": clusters.map(|c| c.to_string()),
                    "samples_to_model_precision": measure(&group, args.steps, |t| t.samples_to_model_precision),
                    "samples_to_policy": measure(&group, args.steps, |t| t.samples_to_policy),
                    "final_model_error_mean": mean(group.iter().map(|t| final_model_error(t))),
                    "final_model_error_per_seed": group.iter().map(|t| final_model_error(t)).collect::<Vec<_>>(),
                    "final_n_types_per_seed": n_types,
                    "recovered_true_k_seeds": n_types.iter().filter(|&&k| k == true_k).count(),
                    "final_type_ari_mean": mean(group.iter().map(|t| t.final_type_ari)),
                    "consecutive_type_ari_min": group.iter().map(|t| t.type_stability.min_ari).fold(1.0, f64::min),
                    "consecutive_type_ari_mean": mean(group.iter().map(|t| t.type_stability.mean_ari)),
                    "updates_with_changed_partition_mean": mean(group.iter().map(|t| t.type_stability.changed_updates as f64)),
                }),
            );
        }
        let precision = |a: Arm| {
            learners[a.label()]["samples_to_model_precision"]["mean"]
                .as_f64()
                .unwrap_or(f64::NAN)
        };
        let ratio = |a: Arm| precision(a) / precision(Arm::TrueK);
        let to_policy = |a: Arm| {
            learners[a.label()]["samples_to_policy"]["mean"]
                .as_f64()
                .unwrap_or(f64::NAN)
        };
        let policy_ratio = |a: Arm| to_policy(a) / to_policy(Arm::TrueK);
        let per_seed_error = |a: Arm| -> Vec<f64> {
            runs.iter()
                .filter(|r| r.0 == true_k && r.1 == a)
                .map(|r| final_model_error(r.3))
                .collect()
        };
        let truth_error = per_seed_error(Arm::TrueK);
        let error_ratio =
            |a: Arm| mean(per_seed_error(a).into_iter()) / mean(truth_error.iter().copied());
        // Seeds on which the wrong K's final model is worse than the true K's (paired by seed).
        let seeds_worse = |a: Arm| {
            per_seed_error(a)
                .iter()
                .zip(&truth_error)
                .filter(|(w, t)| w > t)
                .count()
        };
        let measurably_worse = |a: Arm| {
            ratio(a) >= WORSE
                || policy_ratio(a) >= WORSE
                || (error_ratio(a) >= WORSE && 10 * seeds_worse(a) >= 8 * truth_error.len())
        };
        let seeds_recovered = learners["auto"]["recovered_true_k_seeds"]
            .as_u64()
            .unwrap_or(0);
        within &= ratio(Arm::Auto) <= 1.25;
        worse &= measurably_worse(Arm::TooFew) && measurably_worse(Arm::TooMany);
        recovered &= 10 * seeds_recovered >= 9 * args.seeds;
        cases.push(json!({
            "true_k": true_k,
            "learners": learners,
            "auto_over_k_true": ratio(Arm::Auto),
            "k_too_small_over_k_true": ratio(Arm::TooFew),
            "k_too_large_over_k_true": ratio(Arm::TooMany),
            "k_too_small_policy_over_k_true": policy_ratio(Arm::TooFew),
            "k_too_large_policy_over_k_true": policy_ratio(Arm::TooMany),
            "auto_policy_over_k_true": policy_ratio(Arm::Auto),
            "k_too_small_final_error_over_k_true": error_ratio(Arm::TooFew),
            "k_too_large_final_error_over_k_true": error_ratio(Arm::TooMany),
            "k_too_small_final_error_worse_seeds": seeds_worse(Arm::TooFew),
            "k_too_large_final_error_worse_seeds": seeds_worse(Arm::TooMany),
            "k_too_small_measurably_worse": measurably_worse(Arm::TooFew),
            "k_too_large_measurably_worse": measurably_worse(Arm::TooMany),
            "rmax_over_k_true": ratio(Arm::Rmax),
            "oracle_over_k_true": ratio(Arm::Oracle),
        }));
    }
    json!({
        "experiment": "k-sweep: SC-Rmax learning K against SC-Rmax told the true, too small and too large K, Rmax and the oracle",
        "environment": "grid 16x16, K* terrain types (the first K* of agents::envs::TERRAINS), 4 actions, 5 outcomes",
        "k_values": args.k_values,
        "arms": {
            "auto": "SC-Rmax with K learned (CRP mixture, sc_rmax_auto)",
            "k_true": "SC-Rmax told K = K*",
            "k_too_small": "SC-Rmax told K = max(1, K* - 1)",
            "k_too_large": "SC-Rmax told K = 2 K*",
            "rmax": "Rmax",
            "oracle": "RAM-Rmax with the true types",
        },
        "seeds": args.seeds,
        "first_seed": args.first_seed,
        "steps": args.steps,
        "m": m,
        "epsilon_model": args.epsilon_model,
        "epsilon_policy": args.epsilon_policy,
        "eval_every": args.eval_every,
        "sc_rmax_exploration": args.exploration.name(),
        "auto_probes": !args.no_probe,
        "threshold_rule": "first evaluation after which the measure stays within the threshold to the end of the run; censored at `steps` if never",
        "cases": cases,
        "bars": {
            "auto_within_1_25x_of_k_true_every_case": within,
            "wrong_k_measurably_worse_every_case": worse,
            "measurably_worse_means": format!("mean samples to model precision, or to the policy, at least {WORSE} x that of K = K*, or mean final model error at least {WORSE} x that of K = K* and higher on at least 8 in 10 seeds (paired by seed)"),
            "auto_recovers_k_star_on_9_of_10_seeds_every_case": recovered,
        },
    })
}

/// "Measurably worse": at least this many times the samples of the true `K`.
const WORSE: f64 = 1.1;

fn draw_svg(path: &Path, args: &Args, summary: &Value) -> Result<(), Box<dyn std::error::Error>> {
    let root = SVGBackend::new(path, (900, 560)).into_drawing_area();
    root.fill(&WHITE)?;
    let cases = summary["cases"].as_array().cloned().unwrap_or_default();
    let point = |case: &Value, arm: Arm| {
        let k = case["true_k"].as_f64().unwrap_or(0.0);
        let y = case["learners"][arm.label()]["samples_to_model_precision"]["mean"]
            .as_f64()
            .unwrap_or(1.0)
            .max(1.0);
        (k, y)
    };
    let top = cases
        .iter()
        .flat_map(|c| Arm::ALL.map(|a| point(c, a).1))
        .fold(10.0, f64::max);
    let bottom = cases
        .iter()
        .flat_map(|c| Arm::ALL.map(|a| point(c, a).1))
        .fold(top, f64::min);
    let k_max = args.k_values.iter().copied().max().unwrap_or(8) as f64;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!(
                "Samples to model precision (eps {}) vs true number of types, mean of {} seeds",
                args.epsilon_model, args.seeds
            ),
            ("sans-serif", 18),
        )
        .margin(15)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(0.5f64..k_max + 0.5, (bottom * 0.7..top * 1.4).log_scale())?;
    chart
        .configure_mesh()
        .x_desc("true number of terrain types K*")
        .y_desc("samples (log scale)")
        .draw()?;
    let colours = [RED, BLUE, MAGENTA, CYAN, BLACK, GREEN];
    for (arm, colour) in Arm::ALL.into_iter().zip(colours) {
        let pts: Vec<(f64, f64)> = cases.iter().map(|c| point(c, arm)).collect();
        labelled_line(&mut chart, pts.clone(), arm.label(), colour)?;
        chart.draw_series(pts.into_iter().map(|p| Circle::new(p, 4, colour.filled())))?;
    }
    draw_legend(&mut chart)?;
    root.present()?;
    Ok(())
}
