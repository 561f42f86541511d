//! `bench-ingest`: the learner's ingestion rate over loopback Zenoh, against raw Zenoh, with
//! the policy propagation latency and the learner's memory over a soak.
//!
//! Built only with the `bench` feature:
//! `cargo run --release -p learner --features bench --bin bench-ingest -- --json PATH`.
//!
//! Phases, all on 127.0.0.1 with explicit endpoints on free ports and multicast scouting off:
//! 1. `ingest_core`: [`learner::Ingestor::ingest`] alone, in this process, on grid
//!    transitions and on snake-shaped ones that carry relocations;
//! 2. `soak`: the real learner node in a child process (this binary re-run as `learner`),
//!    fed by `--workers` Zenoh sessions (`workers`);
//! 3. `raw`: the same workers, unthrottled, to a child that only counts;
//! 4. `flood`: a fresh learner child, one legitimate worker, and one hostile session
//!    putting `--flood` well-formed batches of fresh run ids and worker ids;
//! 5. `durability`: a durable learner child on the snake at `--snake-rate`, and the bytes it
//!    writes per hour.
//!
//! The children's stdout and stderr go to files in a temporary directory, removed at the end.
//!
//! Prints a table; `--json PATH` writes one JSON object.

mod child;
mod durability;
mod flood;
mod host;
mod ingest_core;
mod latency;
mod raw;
mod soak;
mod workers;

use agents::envs::EnvArgs;
use anyhow::ensure;
use clap::{Args, Parser, Subcommand};
use durability::durability;
use flood::{hostile_flood, RSS_GROWTH_BOUND_MB};
use host::TempDir;
use learner::LearnerArgs;
use raw::{raw_sink, raw_zenoh, RawSinkArgs};
use serde_json::json;
use soak::learner_soak;
use std::path::PathBuf;
use std::time::Duration;
use workers::payload_bytes;

/// The target rate of learner ingestion, transitions/s.
const BAR_TRANSITIONS_PER_S: f64 = 10_000_000.0;
/// The fleet of every bench node.
pub const FLEET: &str = "bench";
/// The node id of the learner child.
pub const LEARNER_ID: &str = "learner";
/// The node id of the raw-Zenoh sink child.
pub const RAW_SINK_ID: &str = "raw-sink";
/// Distinct pre-built batches each worker cycles through.
pub const POOL_BATCHES: usize = 16;
/// Bound on waiting for a child to come up, drain, or stop.
pub const CHILD_TIMEOUT: Duration = Duration::from_secs(30);

/// Measures the learner's ingestion over loopback Zenoh against raw Zenoh, the policy
/// propagation latency and the learner's memory; see the module docs for the phases.
#[derive(Parser)]
#[command(name = "bench-ingest", version, args_conflicts_with_subcommands = true)]
struct Cli {
    #[command(subcommand)]
    child: Option<ChildRole>,
    #[command(flatten)]
    bench: BenchArgs,
}

/// The roles this binary plays as a child of the bench.
#[derive(Subcommand)]
enum ChildRole {
    /// (internal) The real learner node, exactly as the `learner` binary runs it.
    #[command(hide = true)]
    Learner(Box<LearnerArgs>),
    /// (internal) A subscriber to every transition key that only counts messages and bytes.
    #[command(hide = true)]
    RawSink(RawSinkArgs),
}

/// The bench's options.
#[derive(Args)]
pub struct BenchArgs {
    /// Write the figures as one JSON object here.
    #[arg(long, value_name = "PATH")]
    pub json: Option<PathBuf>,
    /// Length of the learner soak, minutes.
    #[arg(long, default_value_t = 0.25)]
    pub minutes: f64,
    /// Publishing workers (each its own Zenoh session).
    #[arg(long, default_value_t = 4)]
    pub workers: usize,
    /// Transitions per batch (680: a 17 KiB payload at 25 bytes a transition).
    #[arg(long, default_value_t = 680)]
    pub batch: usize,
    /// Unacknowledged batches a worker keeps in flight to the learner.
    #[arg(long, default_value_t = 256)]
    pub window: u64,
    /// The learner's ack cadence, ms (the workers' flow control).
    #[arg(long, default_value_t = 5)]
    pub ack_interval_ms: u64,
    /// Seconds of load before the measurement window of each phase opens.
    #[arg(long, default_value_t = 2.0)]
    pub warmup_seconds: f64,
    /// Length of the raw-Zenoh measurement, seconds.
    #[arg(long, default_value_t = 5.0)]
    pub raw_seconds: f64,
    /// Length of the in-process ingest-core measurement, seconds of ingest time.
    #[arg(long, default_value_t = 1.0)]
    pub core_seconds: f64,
    /// Batches the hostile session puts in the flood phase (each of a fresh run id; the
    /// first half each of a fresh worker id too).
    #[arg(long, default_value_t = 1_000_000)]
    pub flood: u64,
    /// Snake transitions a second in the durability phase (3000: about eight cores of snake
    /// sim workers, at the ~380 transitions/s per core that `bench-sim` measures).
    #[arg(long, default_value_t = 3000.0)]
    pub snake_rate: f64,
    /// Length of the durability measurement, seconds.
    #[arg(long, default_value_t = 20.0)]
    pub durability_seconds: f64,
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    // The workers' sessions open while the child is still starting: zenoh's warning that
    // its scouting delay elapsed before the connection is expected here.
    keyexprs::runtime::init_logging("warn,zenoh::net::runtime::orchestrator=error");
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()?;
    match cli.child {
        Some(ChildRole::Learner(args)) => {
            let summary = rt.block_on(learner::run(*args))?;
            println!("{}", serde_json::to_string(&summary)?);
            Ok(())
        }
        Some(ChildRole::RawSink(args)) => rt.block_on(raw_sink(args)),
        None => rt.block_on(bench(cli.bench)),
    }
}

/// Runs the three phases, prints the table and writes the JSON.
async fn bench(a: BenchArgs) -> anyhow::Result<()> {
    ensure!(
        a.minutes > 0.0
            && a.raw_seconds > 0.0
            && a.core_seconds > 0.0
            && a.durability_seconds > 0.0
            && a.snake_rate > 0.0,
        "durations must be positive"
    );
    ensure!(
        a.workers >= 1 && a.batch >= 1 && a.window >= 1 && a.flood >= 2,
        "--workers, --batch and --window must be at least 1, --flood at least 2"
    );
    let env_hash = EnvArgs::default().spec()?.fingerprint();
    let dir = TempDir(std::env::temp_dir().join(format!("bench-ingest-{}", std::process::id())));
    std::fs::create_dir_all(&dir.0)?;
    let bytes = payload_bytes(a.batch, env_hash)?;
    eprintln!(
        "[1/5] ingest core: Ingestor::ingest in this process, {:.1} s",
        a.core_seconds
    );
    let core = tokio::task::block_in_place(|| ingest_core::ingest_core(a.batch, a.core_seconds))?;
    eprintln!(
        "[2/5] learner soak: {} workers -> learner child (sc_rmax), {:.2} min after {:.1} s warm-up",
        a.workers, a.minutes, a.warmup_seconds
    );
    let soak = learner_soak(&a, env_hash, &dir.0).await?;
    eprintln!(
        "[3/5] raw zenoh: {} workers -> counting sink, {:.1} s",
        a.workers, a.raw_seconds
    );
    let raw = raw_zenoh(&a, env_hash, &dir.0).await?;
    eprintln!(
        "[4/5] hostile flood: {} batches of fresh run and worker ids beside one worker",
        a.flood
    );
    let fl = hostile_flood(&a, env_hash, &dir.0).await?;
    eprintln!(
        "[5/5] durability: a durable learner on the snake at {:.0} transitions/s, {:.0} s",
        a.snake_rate, a.durability_seconds
    );
    let du = durability(&a, &dir.0).await?;

    let raw_tps = raw.messages_per_s * a.batch as f64;
    let ratio = soak.transitions_per_s / raw_tps;
    let lat = &soak.latencies;
    let (p50, p99, max) = (lat.quantile(0.5), lat.quantile(0.99), lat.max_ms);
    let meets = soak.transitions_per_s >= BAR_TRANSITIONS_PER_S;
    let rss_growth = fl.rss_max_mb - fl.rss_before_mb;
    let flood_bounded = rss_growth <= RSS_GROWTH_BOUND_MB;
    let legit_share = fl.legit_during_per_s / fl.legit_before_per_s;
    let rows: Vec<(&str, String)> = vec![
        (
            "batch",
            format!("{} transitions, {bytes} B payload", a.batch),
        ),
        (
            "workers",
            format!(
                "{} (window {} batches, acks every {} ms)",
                a.workers, a.window, a.ack_interval_ms
            ),
        ),
        (
            "ingest core (no transport)",
            format!("{:.2} M transitions/s", core.grid / 1e6),
        ),
        (
            "  with relocations (snake)",
            format!(
                "{:.2} M transitions/s ({:.2} of the grid's)",
                core.relocations / 1e6,
                core.relocations / core.grid
            ),
        ),
        (
            "learner ingest over zenoh",
            format!(
                "{:.2} M transitions/s over {:.1} s [{}: bar {:.0} M/s]",
                soak.transitions_per_s / 1e6,
                soak.window_s,
                if meets { "PASS" } else { "FAIL" },
                BAR_TRANSITIONS_PER_S / 1e6
            ),
        ),
        (
            "  while planning",
            format!(
                "{} policies ({:.1}/s), last v{}",
                soak.policies_published,
                soak.policies_published as f64 / soak.window_s,
                soak.final_policy_version
            ),
        ),
        (
            "raw zenoh put/subscribe",
            format!(
                "{:.2} M transitions/s ({:.0} msg/s, {:.2} GB/s)",
                raw_tps / 1e6,
                raw.messages_per_s,
                raw.bytes_per_s / 1e9
            ),
        ),
        ("learner / raw", format!("{ratio:.3}")),
        (
            "policy latency",
            format!(
                "p50 {p50:.3} ms  p99 {p99:.3} ms  max {max:.3} ms  ({} samples)",
                lat.n
            ),
        ),
        (
            "learner RSS",
            format!(
                "idle {:.1}  start {:.1}  end {:.1}  max {:.1} MiB",
                soak.rss_idle_mb, soak.rss_start_mb, soak.rss_end_mb, soak.rss_max_mb
            ),
        ),
        (
            "transitions published",
            format!("{} (all folded once, 0 rejected)", soak.published),
        ),
        (
            "hostile flood",
            format!(
                "{} batches in {:.1} s ({:.0}/s)",
                fl.flood_batches,
                fl.flood_s,
                fl.flood_batches as f64 / fl.flood_s
            ),
        ),
        (
            "  learner RSS",
            format!(
                "before {:.1}  after {:.1}  max {:.1} MiB  [{}: growth {:.1} MiB, bound {:.0}]",
                fl.rss_before_mb,
                fl.rss_after_mb,
                fl.rss_max_mb,
                if flood_bounded { "PASS" } else { "FAIL" },
                rss_growth,
                RSS_GROWTH_BOUND_MB
            ),
        ),
        (
            "  legitimate worker",
            format!(
                "{:.2} M transitions/s before, {:.2} M/s during ({legit_share:.2} of before)",
                fl.legit_before_per_s / 1e6,
                fl.legit_during_per_s / 1e6
            ),
        ),
        (
            "  learner kept",
            format!(
                "{} worker ids refused, {} batches without room, {} runs retired, {} forgotten",
                fl.end.rejected.worker_cap,
                fl.end.rejected.run_cap,
                fl.end.retired_runs,
                fl.end.forgotten_runs
            ),
        ),
        (
            "durability (snake)",
            format!(
                "{:.1} MB/hour written at {:.0} transitions/s ({:.1} B a transition)",
                du.bytes_per_hour / 1e6,
                du.transitions as f64 / du.window_s,
                du.bytes_written as f64 / du.transitions.max(1) as f64
            ),
        ),
        (
            "  whole state every 500 ms",
            format!(
                "{:.1} MB/hour (snapshot {:.2} MB): {:.0}x more",
                du.whole_state_bytes_per_hour / 1e6,
                du.snapshot_bytes as f64 / 1e6,
                du.whole_state_bytes_per_hour / du.bytes_per_hour
            ),
        ),
    ];
    for (k, v) in &rows {
        println!("{k:<28} {v}");
    }
    if soak.untimestamped > 0 {
        println!(
            "warning: {} policies arrived without a timestamp",
            soak.untimestamped
        );
    }
    let flood_out = json!({
        "batches": fl.flood_batches,
        "s": fl.flood_s,
        "rss_before_mb": fl.rss_before_mb,
        "rss_after_mb": fl.rss_after_mb,
        "rss_max_mb": fl.rss_max_mb,
        "rss_growth_mb": rss_growth,
        "rss_growth_bound_mb": RSS_GROWTH_BOUND_MB,
        "rss_bounded": flood_bounded,
        "legit_before_transitions_per_s": fl.legit_before_per_s,
        "legit_during_transitions_per_s": fl.legit_during_per_s,
        "legit_during_over_before": legit_share,
        "worker_cap": fl.end.rejected.worker_cap,
        "run_cap": fl.end.rejected.run_cap,
        "rejected_total": fl.end.rejected.total(),
        "retired_runs": fl.end.retired_runs,
        "forgotten_runs": fl.end.forgotten_runs,
        "sim_transitions": fl.end.sim_transitions,
    });
    let durability_out = json!({
        "window_s": du.window_s,
        "snake_rate": a.snake_rate,
        "transitions": du.transitions,
        "bytes_written": du.bytes_written,
        "bytes_per_hour": du.bytes_per_hour,
        "snapshot_bytes": du.snapshot_bytes,
        "whole_state_every_500ms_bytes_per_hour": du.whole_state_bytes_per_hour,
        "whole_state_over_measured": du.whole_state_bytes_per_hour / du.bytes_per_hour,
    });
    let out = json!({
        "transitions_per_s": soak.transitions_per_s,
        "raw_zenoh_transitions_per_s": raw_tps,
        "ingest_over_raw_ratio": ratio,
        "latency_p50_ms": p50,
        "latency_p99_ms": p99,
        "latency_max_ms": max,
        "latency_samples": lat.n,
        "rss_start_mb": soak.rss_start_mb,
        "rss_end_mb": soak.rss_end_mb,
        "rss_idle_mb": soak.rss_idle_mb,
        "rss_max_mb": soak.rss_max_mb,
        "ingest_core_transitions_per_s": core.grid,
        "ingest_core_relocations_transitions_per_s": core.relocations,
        "ingest_core_relocations_over_grid": core.relocations / core.grid,
        "raw_zenoh_messages_per_s": raw.messages_per_s,
        "raw_zenoh_bytes_per_s": raw.bytes_per_s,
        "learner_messages_per_s": soak.transitions_per_s / a.batch as f64,
        "policies_published": soak.policies_published,
        "policies_per_s": soak.policies_published as f64 / soak.window_s,
        "transitions_published": soak.published,
        "bar_transitions_per_s": BAR_TRANSITIONS_PER_S,
        "meets_bar": meets,
        "minutes": a.minutes,
        "window_s": soak.window_s,
        "workers": a.workers,
        "batch_transitions": a.batch,
        "batch_bytes": bytes,
        "window_batches": a.window,
        "ack_interval_ms": a.ack_interval_ms,
        "flood": flood_out,
        "durability": durability_out,
        "what": "transitions_per_s: sim transitions folded by the real learner node (child process, sc_rmax on the 16x16 grid, EM + planning on the default cadence) per second of its uptime after the warm-up, fed over loopback Zenoh by `workers` peer sessions publishing TransitionBatch payloads of `batch_transitions` with ack-window flow control; raw_zenoh_*: the same payloads unthrottled to a child whose subscriber only counts; latency: Zenoh HLC timestamp of the learner's policy put to decode at each worker, during the soak; rss: learner child VmRSS (MiB) before load (idle), after the warm-up (start), at the end of the soak (end), max over the soak; ingest_core: Ingestor::ingest alone in-process on 1024 fresh payloads per round, of grid transitions; ingest_core_relocations: the same on uniformly drawn snake transitions, each with a relocation whose moments are folded too; flood: a fresh learner child beside one legitimate worker (window-flow-controlled) while a hostile session puts flood_batches one-transition batches, each of a fresh run id, the first half each of a fresh worker id too, the second half from 512 of those ids; rss growth = max over the flood minus before it; legit rates from the worker's contiguous acks over 3 s before the flood and over the flood; durability: a durable learner child (state dir in a temp dir, 500 ms ack cadence) on the snake fed snake_rate transitions/s with relocations by one worker for window_s, bytes_written from its stats (snapshots + ingest log), per hour; whole_state_every_500ms: its snapshot's size twice a second, what writing the whole state at every round costs",
    });
    if let Some(path) = &a.json {
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent)?;
        }
        std::fs::write(path, serde_json::to_string_pretty(&out)?)?;
        println!("wrote {}", path.display());
    }
    Ok(())
}
