//! `snake-fig`: the paper's Fig. 3 on the physics snake MDP (issue 13, item 6). Rmax, SC-Rmax
//! told `K`, SC-Rmax learning `K` and the known-type oracle act on the physics with the same
//! `m`, `gamma` and seeds, on the default layout and two more. Each is scored against a
//! reference model estimated from a large cached physics sample ([`sim::reference`]).
//!
//! ```text
//! cargo run --release -p sim --bin snake-fig -- --seeds 5 --out target/snake_fig
//! ```

use agents::experiment::{bootstrap_ci, censored_measure, mean, median, paired_ratio};
use agents::experiment::{resampled_mean, settle};
use agents::learners::{Clusters, OutcomeLikelihood};
use agents::planning::ValueIteration;
use clap::Parser;
use serde_json::{json, Value};
use sim::config::SimConfig;
use sim::reference::{load_or_estimate, ReferenceModel, ReferencePlan, ReferenceScore};
use sim::render::write_atomically;
use sim::terrain::Terrain;
use sim::type_map::{cell_terrains, layouts, oracle_types, run};
use sim::type_map::{SnakeLearner, TypeMapPlan, TypeMapRun};
use sim::world::map_jobs;
use std::path::PathBuf;
use std::time::Instant;

#[path = "snake_fig/figure.rs"]
mod figure;

#[derive(Parser, Debug)]
#[command(
    about = "Fig. 3 on the physics snake MDP: Rmax, SC-Rmax (told K and auto) and the oracle",
    long_about = "Fig. 3 on the physics snake MDP.\n\n\
        Rmax, SC-Rmax told K, SC-Rmax learning K (auto) and the known-type oracle each act on \
        their own greedy policy with --snakes snakes in one Rapier world, with the same m, \
        gamma and seeds, on the config's seeded layout and two more seeds of it. The optimal \
        policy and the true model of a physics MDP have no closed form, so each layout first \
        gets a reference model: P(o | s, a) from --reference-samples physics transitions of \
        every (state, action), cached in --out/reference (the first run of a layout takes a few \
        minutes). Every --eval-every transitions a run records its model's mean L1 error and \
        its greedy policy's value gap on the reference, against the reference policy (optimal \
        on the reference pooled by the true types: the per-pair optimum mostly exploits the \
        reference's noise), and its type map's ARI and one-to-one agreement against the \
        terrain. Writes snake_fig.json (summary and every run), \
        snake_fig.csv (every evaluation) and snake_fig.svg (median curves) into --out, and \
        prints the samples to policy and to model precision with bootstrap intervals, \
        censoring flags and the ratios."
)]
struct Args {
    /// Simulation config (JSON); the built-in defaults (sim/config/snake.default.json) without one.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Seeds per layout and learner.
    #[arg(long, default_value_t = 5, value_parser = clap::value_parser!(u64).range(1..))]
    seeds: u64,
    /// Layouts: the first this many of the default seeded layout and its two more seeds.
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u64).range(1..=3))]
    layouts: u64,
    /// Transitions per run (over every snake).
    #[arg(long, default_value_t = 30_000, value_parser = clap::value_parser!(u64).range(1..))]
    samples: u64,
    /// Snakes in the world.
    #[arg(long, default_value_t = 8, value_parser = clap::value_parser!(u64).range(1..=64))]
    snakes: u64,
    /// Evaluate every this many transitions.
    #[arg(long, default_value_t = 500, value_parser = clap::value_parser!(u64).range(1..))]
    eval_every: u64,
    /// SC-Rmax's told number of types (the default layouts have 4 terrains).
    #[arg(long, default_value_t = 4, value_parser = clap::value_parser!(u64).range(1..=16))]
    k: u64,
    /// Known-ness threshold m of every learner (the learner's default).
    #[arg(long, default_value_t = 10.0)]
    m: f64,
    /// Model precision: mean L1 error of P(s' | s, a) against the reference at or below this.
    #[arg(long, default_value_t = 0.6)]
    epsilon_model: f64,
    /// Policy thresholds, comma-separated: V°(start) - V^pi(start) <= epsilon (V°(start) -
    /// V^rand(start)) on the reference, V° the reference policy's value (optimal on the laws
    /// pooled by the true types) and V^rand the uniformly random policy's. Each is reported.
    #[arg(long, value_delimiter = ',', default_value = "0.5,0.25,0.1")]
    epsilon_policy: Vec<f64>,
    /// Reference samples of every non-terminal (state, action).
    #[arg(long, default_value_t = 40, value_parser = clap::value_parser!(u64).range(2..=10_000))]
    reference_samples: u64,
    /// Primitives a reference snake walks before it is placed again.
    #[arg(long, default_value_t = 4, value_parser = clap::value_parser!(u64).range(1..=100))]
    reference_walk: u64,
    /// Threads (runs in parallel; each run's numbers do not depend on it).
    #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u32).range(1..))]
    threads: u32,
    /// Output directory (the reference cache goes in its `reference/`).
    #[arg(long, default_value = "target/snake_fig")]
    out: PathBuf,
}

/// One layout's reference, as the report states it.
fn reference_summary(
    name: &str,
    r: &ReferenceModel,
    cached: bool,
    score: &ReferenceScore,
) -> Value {
    json!({
        "layout": name,
        "samples_per_pair": r.plan.samples_per_pair,
        "fewest_samples_of_a_pair": r.samples.iter().copied().filter(|&n| n > 0).min(),
        "transitions": r.transitions,
        "seconds": r.seconds,
        "cached": cached,
        "split_half_l1": r.split_half_l1,
        "estimated_error_l1": r.error(),
        "reference_policy_value_at_start": score.reference_value(),
        "per_pair_optimum_at_start": score.per_pair_optimum(),
        "random_policy_value_at_start": score.random_value(),
    })
}

/// Samples until the model error, and until the policy gap at each `--epsilon-policy`, settle
/// (`None`: censored).
fn thresholds(r: &TypeMapRun, args: &Args) -> (Option<usize>, Vec<Option<usize>>) {
    let Some(t) = &r.reference else {
        return (None, vec![None; args.epsilon_policy.len()]);
    };
    let scale = t.reference_value - t.random_value;
    (
        settle(&r.eval_samples, &t.model_error, args.epsilon_model),
        args.epsilon_policy
            .iter()
            .map(|e| settle(&r.eval_samples, &t.policy_gap, e * scale))
            .collect(),
    )
}

/// The JSON key of a policy threshold.
fn policy_key(epsilon: f64) -> String {
    format!("epsilon_{epsilon}")
}

/// Mean, median and bootstrap interval of one final value over seeds.
fn final_value(xs: &[f64]) -> Value {
    json!({
        "mean": mean(xs),
        "median": median(xs),
        "mean_ci95": bootstrap_ci(xs.len(), |i| resampled_mean(xs, i)).map(|(l, h)| [l, h]),
        "per_seed": xs,
    })
}

/// The summary of one layout's runs of each learner, and the ratios.
fn summarise_layout(
    layout: &str,
    learners: &[SnakeLearner],
    runs: &[TypeMapRun],
    args: &Args,
) -> Value {
    let budget = args.samples as usize;
    let mut per = serde_json::Map::new();
    for l in learners {
        let group: Vec<&TypeMapRun> = runs
            .iter()
            .filter(|r| r.layout == layout && r.learner == l.name())
            .collect();
        let (model, policy): (Vec<_>, Vec<_>) = group.iter().map(|r| thresholds(r, args)).unzip();
        let to_policy: serde_json::Map<String, Value> = args
            .epsilon_policy
            .iter()
            .enumerate()
            .map(|(i, &e)| {
                let per_seed: Vec<Option<usize>> = policy.iter().map(|p| p[i]).collect();
                (policy_key(e), censored_measure(&per_seed, budget))
            })
            .collect();
        let last = |f: &dyn Fn(&TypeMapRun) -> Option<f64>| -> Vec<f64> {
            group.iter().filter_map(|r| f(r)).collect()
        };
        per.insert(
            l.name(),
            json!({
                "samples_to_policy": to_policy,
                "samples_to_model_precision": censored_measure(&model, budget),
                "final_ari": final_value(&last(&|r| r.ari.last().copied())),
                "final_agreement": final_value(&last(&|r| r.agreement.last().copied())),
                "final_types": final_value(&last(&|r| r.n_types.last().map(|&n| n as f64))),
                "final_model_error": final_value(&last(&|r| r.reference.as_ref()?.model_error.last().copied())),
            }),
        );
    }
    let ratio = |a: &SnakeLearner, b: &SnakeLearner| -> Value {
        let (a, b) = (&per[&a.name()], &per[&b.name()]);
        let to_policy: serde_json::Map<String, Value> = args
            .epsilon_policy
            .iter()
            .map(|&e| {
                let k = policy_key(e);
                let r = paired_ratio(&a["samples_to_policy"][&k], &b["samples_to_policy"][&k]);
                (k, r)
            })
            .collect();
        json!({
            "samples_to_policy": to_policy,
            "samples_to_model_precision": paired_ratio(&a["samples_to_model_precision"], &b["samples_to_model_precision"]),
        })
    };
    let mut ratios = serde_json::Map::new();
    for a in learners {
        for b in learners {
            let wanted = matches!(
                (a, b),
                (SnakeLearner::Rmax, SnakeLearner::ScRmax(_))
                    | (SnakeLearner::ScRmax(_), SnakeLearner::Oracle)
                    | (SnakeLearner::Rmax, SnakeLearner::Oracle)
            );
            if wanted {
                ratios.insert(format!("{}_over_{}", a.name(), b.name()), ratio(a, b));
            }
        }
    }
    json!({ "layout": layout, "learners": per, "ratios": ratios })
}

/// `mean [lo, hi] (median m, c censored)` of a censored measure, for the console.
fn measure_line(v: &Value) -> String {
    let ci = v["mean_ci95"]
        .as_array()
        .map(|a| {
            format!(
                "[{:.0}, {:.0}]",
                a[0].as_f64().unwrap_or(f64::NAN),
                a[1].as_f64().unwrap_or(f64::NAN)
            )
        })
        .unwrap_or_default();
    format!(
        "{:.0} {ci} (median {:.0}, {} censored)",
        v["mean"].as_f64().unwrap_or(f64::NAN),
        v["median"].as_f64().unwrap_or(f64::NAN),
        v["censored_runs"]
    )
}

fn main() -> anyhow::Result<()> {
    keyexprs::runtime::init_logging("warn");
    let args = Args::parse();
    anyhow::ensure!(
        !args.epsilon_policy.is_empty(),
        "--epsilon-policy needs a value"
    );
    let named = [("--m", args.m), ("--epsilon-model", args.epsilon_model)];
    let policy = args.epsilon_policy.iter().map(|&e| ("--epsilon-policy", e));
    for (name, v) in named.into_iter().chain(policy) {
        anyhow::ensure!(
            v.is_finite() && v > 0.0,
            "{name} must be positive (got {v})"
        );
    }
    let cfg = SimConfig::load_or_default(args.config.as_deref())?;
    let maps: Vec<(String, SimConfig)> = layouts(&cfg)
        .into_iter()
        .take(args.layouts as usize)
        .collect();
    let learners = [
        SnakeLearner::Rmax,
        SnakeLearner::ScRmax(Clusters::Fixed(args.k as usize)),
        SnakeLearner::ScRmax(Clusters::Auto),
        SnakeLearner::Oracle,
    ];
    let t0 = Instant::now();
    let plan = ReferencePlan {
        samples_per_pair: args.reference_samples as usize,
        walk: args.reference_walk as usize,
        seed: 0x5eed_f163,
    };
    let mut references = Vec::new();
    let mut reference_report = Vec::new();
    for (name, c) in &maps {
        let (r, cached) =
            load_or_estimate(c, &plan, &args.out.join("reference"), args.threads as usize)?;
        c.validate()?;
        let spec = c.task().spec();
        let vi = ValueIteration::default();
        let truth = cell_terrains(&Terrain::from_config(&c.terrain)?);
        let types = oracle_types(&truth, spec.sites.n_frames());
        let score = ReferenceScore::new(&r.probs, &spec, vi, &types);
        let scale = score.reference_value() - score.random_value();
        // The mark's own noise: pi° of one half, judged on the other half against its pi°;
        // and, for contrast, the per-pair optimum of one half judged the same way.
        let (half0, half1) = (r.half_probs(0), r.half_probs(1));
        let (score0, score1) = (
            ReferenceScore::new(&half0, &spec, vi, &types),
            ReferenceScore::new(&half1, &spec, vi, &types),
        );
        let mark_noise =
            (score1.reference_value() - score1.value_of(score0.reference_policy())) / scale;
        let per_pair_noise = (score1.per_pair_optimum()
            - score1.value_of(&score1.optimal_policy_on(&half0)))
            / scale;
        let floor = score.type_floor(&types);
        eprintln!(
            "reference {name}: {} transitions in {:.0} s{}, estimated L1 error {:.3}, true types' floor {floor:.3}; \
             V°(start) {:.3}, random policy {:.3}, per-pair optimum {:.3}; \
             one half's pi° judged by the other misses {mark_noise:.2} of the advantage (per-pair optimum: {per_pair_noise:.2})",
            r.transitions,
            r.seconds,
            if cached { " (cached)" } else { "" },
            r.error(),
            score.reference_value(),
            score.random_value(),
            score.per_pair_optimum(),
        );
        let mut summary = reference_summary(name, &r, cached, &score);
        summary["true_type_floor_l1"] = json!(floor);
        summary["reference_policy_half_on_half_miss"] = json!(mark_noise);
        summary["per_pair_optimum_half_on_half_miss"] = json!(per_pair_noise);
        reference_report.push(summary);
        references.push(r);
    }
    let type_plan = |learner| TypeMapPlan {
        samples: args.samples as usize,
        snakes: args.snakes as usize,
        eval_every: args.eval_every as usize,
        learner,
        m: args.m,
    };
    let mut jobs = Vec::new();
    for i in 0..maps.len() {
        for &l in &learners {
            for seed in 0..args.seeds {
                jobs.push((i, l, seed));
            }
        }
    }
    let mut runs = map_jobs(&jobs, args.threads as usize, |&(i, l, seed)| {
        let (name, c) = &maps[i];
        let r = run(c, name, &type_plan(l), OutcomeLikelihood::snake(), seed, Some(&references[i]));
        if let Ok(r) = &r {
            let (model, policy) = thresholds(r, &args);
            let at = |p: Option<usize>| p.map_or("censored".into(), |s| s.to_string());
            let policy: Vec<String> = policy.into_iter().map(at).collect();
            eprintln!(
                "{name} {} seed {seed}: policy at {} (epsilon {:?}), model precision at {}, ARI {:.2}, agreement {:.2}, {} types",
                r.learner,
                policy.join("/"),
                args.epsilon_policy,
                model.map_or("censored".into(), |s| s.to_string()),
                r.ari.last().unwrap_or(&0.0),
                r.agreement.last().unwrap_or(&0.0),
                r.n_types.last().unwrap_or(&0),
            );
        }
        r
    })
    .into_iter()
    .collect::<anyhow::Result<Vec<_>>>()?;
    runs.sort_by(|a, b| (&a.layout, &a.learner, a.seed).cmp(&(&b.layout, &b.learner, b.seed)));
    let summary: Vec<Value> = maps
        .iter()
        .map(|(name, _)| summarise_layout(name, &learners, &runs, &args))
        .collect();
    for s in &summary {
        println!("{}:", s["layout"].as_str().unwrap_or(""));
        for l in &learners {
            let v = &s["learners"][l.name()];
            let policy: Vec<String> = args
                .epsilon_policy
                .iter()
                .map(|&e| {
                    format!(
                        "{e}: {}",
                        measure_line(&v["samples_to_policy"][policy_key(e)])
                    )
                })
                .collect();
            println!(
                "  {:<14} policy {}; model precision {}; final ARI {:.2}, agreement {:.2}",
                l.name(),
                policy.join("; "),
                measure_line(&v["samples_to_model_precision"]),
                v["final_ari"]["mean"].as_f64().unwrap_or(f64::NAN),
                v["final_agreement"]["mean"].as_f64().unwrap_or(f64::NAN),
            );
        }
        if let Some(ratios) = s["ratios"].as_object() {
            for (k, r) in ratios {
                for &e in &args.epsilon_policy {
                    let p = &r["samples_to_policy"][policy_key(e)];
                    println!(
                        "  {k} on the policy at {e}: {:.2} (median ratio {:.2}, {})",
                        p["mean_ratio"].as_f64().unwrap_or(f64::NAN),
                        p["median_ratio"].as_f64().unwrap_or(f64::NAN),
                        p["bound"].as_str().unwrap_or("")
                    );
                }
            }
        }
    }
    let report = json!({
        "plan": {
            "seeds": args.seeds,
            "samples": args.samples,
            "snakes": args.snakes,
            "eval_every": args.eval_every,
            "m": args.m,
            "told_k": args.k,
            "evidence": "gaussian (the continuous relocation)",
            "epsilon_model": args.epsilon_model,
            "epsilon_model_means": "mean over non-terminal state-actions of sum_s' |P_hat(s'|s,a) - P_ref(s'|s,a)|",
            "epsilon_policy": args.epsilon_policy,
            "epsilon_policy_means": "V°(start) - V^pi(start) <= epsilon_policy (V°(start) - V^rand(start)), pi the learner's greedy policy, ° the reference policy (optimal on the reference pooled by the true types and headings), rand the uniformly random policy, all valued on the reference",
            "threshold_rule": "first evaluation after which the measure stays within the threshold to the end of the run; censored at `samples` if never",
            "reference": plan,
        },
        "seconds": t0.elapsed().as_secs_f64(),
        "references": reference_report,
        "summary": summary,
        "runs": runs,
    });
    std::fs::create_dir_all(&args.out)?;
    write_atomically(
        &args.out.join("snake_fig.json"),
        &serde_json::to_vec_pretty(&report)?,
    )?;
    write_atomically(
        &args.out.join("snake_fig.csv"),
        figure::csv(&runs).as_bytes(),
    )?;
    figure::draw(&args.out.join("snake_fig.svg"), &maps, &learners, &runs)?;
    eprintln!(
        "wrote {}/snake_fig.{{json,csv,svg}} in {:.0} s",
        args.out.display(),
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}
