//! `snakectl up`: a whole cluster on this machine in one command.
//!
//! snakectl itself is the Zenoh router, listening on `--listen` (default: a free loopback
//! port, printed at start so other tools can connect). The learner and the N sim workers are
//! separate processes of this same executable (`snakectl learner`, `snakectl sim-worker`)
//! that connect to it over TCP as Zenoh clients: nothing depends on multicast. Progress comes from the
//! nodes' stats. On Ctrl-C, SIGTERM or after `--duration` the workers are stopped first (they
//! drain their last acknowledgements), then the learner (it checkpoints); then a summary.

use super::router::open_router;
use super::summary::JsonOut;
use agents::envs::EnvArgs;
use indicatif::{ProgressBar, ProgressStyle};
use keyexprs::runtime::{free_port, watch_stats, ChildProc, NodeStats, ZenohArgs};
use keyexprs::{FleetKeys, LearnerStats, WorkerStats};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Options of `snakectl up`.
#[derive(Debug, Clone, clap::Args)]
pub struct UpArgs {
    /// Zenoh: `--listen` is where the cluster can be reached [default: a free loopback port].
    #[command(flatten)]
    pub zenoh: ZenohArgs,
    /// Environment of the whole cluster.
    #[command(flatten)]
    pub env: EnvArgs,
    /// Sim worker processes.
    #[arg(long, default_value_t = 3)]
    pub workers: usize,
    /// Environments per worker.
    #[arg(long, default_value_t = 4)]
    pub envs_per_worker: usize,
    /// Steps per second of each environment (0: as fast as it goes).
    #[arg(long, default_value_t = 500.0)]
    pub rate: f64,
    /// Agent: sc_rmax, rmax or oracle.
    #[arg(long, default_value = "sc_rmax")]
    pub agent: String,
    /// SC-Rmax's number of terrain types: `auto` learns it, a number fixes it.
    #[arg(long, default_value = "auto")]
    pub clusters: agents::learners::Clusters,
    /// How SC-Rmax explores: `model-bonus` (every pair on the learned model, with a bonus where
    /// a state's type or its type-action model is unfinished) or `rmax-state` (the paper's).
    #[arg(long, default_value_t = agents::learners::ExplorationMode::ModelBonus)]
    pub exploration: agents::learners::ExplorationMode,
    /// Stop after this many seconds [default: until Ctrl-C].
    #[arg(long)]
    pub duration: Option<f64>,
    /// Where the learner keeps its state (durable by default).
    #[command(flatten)]
    pub state: learner::StateArgs,
    /// Let `--listen` reach beyond loopback without an access-control list (what
    /// `snakectl router --insecure` allows; for a closed lab network only).
    #[arg(long)]
    pub insecure: bool,
    /// Where the nodes' stdout/stderr go [default: a new directory under the temp dir].
    #[arg(long, value_name = "DIR")]
    pub log_dir: Option<PathBuf>,
    /// `--json FILE`: also write the summary there.
    #[command(flatten)]
    pub json: JsonOut,
}

/// What `snakectl up` reports at the end.
#[derive(Debug, Clone, Serialize)]
pub struct UpSummary {
    /// The cluster endpoint.
    pub endpoint: String,
    /// Wall time of the run.
    pub seconds: f64,
    /// The learner's final summary line (policy version, counts, rejections, lag).
    pub learner: serde_json::Value,
    /// Each worker's final summary line.
    pub workers: BTreeMap<String, serde_json::Value>,
    /// The last learner stats seen.
    pub last_learner_stats: Option<LearnerStats>,
}

/// The latest stats of every node, filled by the stats subscriber.
#[derive(Default)]
struct Progress {
    learner: Option<LearnerStats>,
    workers: BTreeMap<String, WorkerStats>,
}

impl Progress {
    fn line(&self, t: f64) -> String {
        let Some(l) = &self.learner else {
            return format!("{t:6.1}s  waiting for the learner's stats...");
        };
        let ret = if self.workers.is_empty() {
            0.0
        } else {
            self.workers.values().map(|w| w.mean_return).sum::<f64>() / self.workers.len() as f64
        };
        format!(
            "{t:6.1}s  {:>9.0} tr/s  policy v{:<5} known {:5.1}%  return {:.3}  transitions {}  workers {}",
            l.transitions_per_s,
            l.policy_version,
            100.0 * l.known_fraction,
            ret,
            l.sim_transitions + l.real_transitions,
            self.workers.len()
        )
    }
}

/// Runs a local cluster; returns its summary.
pub(super) async fn run(args: UpArgs) -> anyhow::Result<UpSummary> {
    let started = Instant::now();
    let keys = FleetKeys::new(&args.zenoh.fleet)?;
    let endpoint = match args.zenoh.listen.first() {
        Some(e) => e.clone(),
        None => format!("tcp/127.0.0.1:{}", free_port()?),
    };
    let log_dir = match &args.log_dir {
        Some(d) => d.clone(),
        None => std::env::temp_dir().join(format!("snakectl-{}", std::process::id())),
    };
    std::fs::create_dir_all(&log_dir)?;
    let mut router_args = args.zenoh.clone();
    router_args.listen = vec![endpoint.clone()];
    let router = open_router(&router_args, args.insecure).await?;
    println!("cluster endpoint: {endpoint}");
    println!("logs: {}", log_dir.display());

    let progress = Arc::new(Mutex::new(Progress::default()));
    let _stats = {
        let progress = progress.clone();
        watch_stats(&router, &keys, move |_, id, stats| {
            let mut p = progress.lock().unwrap_or_else(|e| e.into_inner());
            match stats {
                Some(NodeStats::Learner(l)) => p.learner = Some(l),
                Some(NodeStats::Sim(w)) => {
                    p.workers.insert(id.to_owned(), w);
                }
                _ => {}
            }
        })
        .await
        .map_err(anyhow::Error::from_boxed)?
    };

    let exe = std::env::current_exe()?;
    // Clients: the router forwards everything between them (peers would try to reach each
    // other directly, and these listen nowhere).
    let mut child_zenoh = ZenohArgs::connecting_to(&args.zenoh.fleet, &endpoint);
    child_zenoh.mode = Some(keyexprs::runtime::Mode::Client);
    let mut common = child_zenoh.to_cli();
    common.extend(args.env.to_cli());
    let mut learner_args = vec!["learner".to_owned()];
    learner_args.extend(common.iter().cloned());
    learner_args.extend([
        "--agent".to_owned(),
        args.agent.clone(),
        "--clusters".to_owned(),
        args.clusters.to_string(),
        "--exploration".to_owned(),
        args.exploration.to_string(),
    ]);
    learner_args.extend(args.state.to_cli());
    let mut learner = ChildProc::spawn("learner", &exe, &learner_args, &log_dir)?;
    let mut workers = Vec::new();
    for i in 0..args.workers {
        let mut a = vec!["sim-worker".to_owned()];
        a.extend(common.iter().cloned());
        a.extend([
            "--id".to_owned(),
            format!("w{i}"),
            "--seed".to_owned(),
            i.to_string(),
            "--envs".to_owned(),
            args.envs_per_worker.to_string(),
            "--rate".to_owned(),
            args.rate.to_string(),
        ]);
        workers.push(ChildProc::spawn(&format!("w{i}"), &exe, &a, &log_dir)?);
    }

    let bar = ProgressBar::new_spinner();
    bar.set_style(ProgressStyle::with_template("{spinner} {msg}")?);
    let stop = keyexprs::runtime::wait_for_stop(args.duration);
    tokio::pin!(stop);
    let mut tick = tokio::time::interval(Duration::from_millis(250));
    loop {
        tokio::select! {
            _ = &mut stop => break,
            _ = tick.tick() => {
                let t = started.elapsed().as_secs_f64();
                bar.set_message(progress.lock().unwrap_or_else(|e| e.into_inner()).line(t));
                bar.tick();
                if let Some(s) = learner.exited() {
                    bar.println(format!("learner exited early ({s}); see {}", log_dir.display()));
                    break;
                }
            }
        }
    }
    bar.finish_and_clear();
    println!("stopping...");
    let summary = tokio::task::spawn_blocking(move || {
        for w in &workers {
            w.terminate();
        }
        let mut finals = BTreeMap::new();
        for w in &mut workers {
            w.wait_or_kill(Duration::from_secs(8));
            finals.insert(w.name.clone(), summary_line(w));
        }
        learner.stop(Duration::from_secs(10));
        (summary_line(&learner), finals)
    })
    .await?;
    let last = progress
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .learner
        .clone();
    router.close().await.map_err(anyhow::Error::from_boxed)?;
    let out = UpSummary {
        endpoint,
        seconds: started.elapsed().as_secs_f64(),
        learner: summary.0,
        workers: summary.1,
        last_learner_stats: last,
    };
    print_summary(&out);
    args.json.write(&out)?;
    Ok(out)
}

/// The last JSON line a node printed on stdout (its summary), or `null`.
fn summary_line(node: &ChildProc) -> serde_json::Value {
    node.last_json_line(|_| true)
        .unwrap_or(serde_json::Value::Null)
}

fn print_summary(s: &UpSummary) {
    println!("summary after {:.1} s (cluster {})", s.seconds, s.endpoint);
    let l = &s.learner;
    println!(
        "  learner: policy v{}  sim transitions {}  real {}  duplicates {}  rejected {}",
        l["policy_version"],
        l["sim_transitions"],
        l["real_transitions"],
        l["duplicates"],
        l["rejected"]
    );
    if let Some(st) = &s.last_learner_stats {
        println!(
            "  known {:.1}%  types {}  last rate {:.0} tr/s",
            100.0 * st.known_fraction,
            st.n_types,
            st.transitions_per_s
        );
    }
    for (name, w) in &s.workers {
        println!(
            "  {name}: transitions {}  acked {}  dropped {}  episodes {}  mean return {}",
            w["transitions"],
            w["acked_transitions"],
            w["dropped_transitions"],
            w["episodes"],
            w["mean_return"]
        );
    }
}
