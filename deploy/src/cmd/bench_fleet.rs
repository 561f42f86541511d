//! `snakectl bench-fleet`: a fleet across a shaped link, measured against the link itself.
//!
//! Two network-namespace hosts ([`crate::lab`], needs root): a hub with the router, a
//! `snakectl relay` in front of it and the learner, and a remote host with the sim workers,
//! whose link to the hub has `--delay-ms` ± `--jitter-ms` of one-way delay (the relay) and an
//! uplink held to `--rate-kbit` (`tbf`). Three phases, one run:
//! 1. **raw delay**: `link-probe send` on the hub puts small stamped payloads, 20 a second,
//!    and `link-probe receive` on the remote host reads their one-way delay;
//! 2. **raw capacity**: `link-probe send` on the remote host puts payloads of a full
//!    worker batch's wire size as fast as the link takes them, to a receiver on the hub;
//! 3. **the fleet**, twice: the learner on the hub and `--workers` grid sim workers on the
//!    remote host, first on a light load (each environment at 25 steps a second), then
//!    unthrottled, which fills the uplink. Policy propagation is each worker's `age_ms` of
//!    every policy it switches to (learner → remote worker, one clock); the ingest rate is
//!    the growth of `sim_transitions` between policies issued in the measurement window,
//!    read by a watcher on the hub.
//!
//! Prints a table; `--json PATH` writes one JSON object. Not a test: the figures depend on
//! the machine's load.

use super::JsonOut;
use crate::lab::{Host, Lab};
use agents::experiment::percentile;
use agents::model::Transition;
use keyexprs::runtime::ChildProc;
use keyexprs::{encode, BatchStamp, PackedTransitions, Source};
use serde_json::{json, Value};
use std::path::PathBuf;
use std::time::{Duration, Instant};

const ROUTER_PORT: u16 = 7447;
const RELAY_PORT: u16 = 7448;
const FLEET: &str = "bench-fleet";
/// Transitions a sim worker batch holds by default (`sim-worker --batch`).
const WORKER_BATCH: usize = 256;
/// Steps a second of each environment in the light-load run (4 environments a worker).
const LIGHT_RATE: &str = "25";
/// Raw-delay payloads a second.
const PROBE_RATE: &str = "20";
/// Bound on a child's start, exit or summary.
const CHILD_LIMIT: Duration = Duration::from_secs(30);

/// Options of `snakectl bench-fleet`.
#[derive(Debug, Clone, clap::Args)]
pub struct BenchFleetArgs {
    /// One-way delay of the remote host's link, ms.
    #[arg(long, default_value_t = 20)]
    pub delay_ms: u64,
    /// The delay varies uniformly by up to this much either way, ms.
    #[arg(long, default_value_t = 5)]
    pub jitter_ms: u64,
    /// The remote host's uplink, kbit/s (`tbf`).
    #[arg(long, default_value_t = 8000)]
    pub rate_kbit: u32,
    /// Sim workers on the remote host (grid, unthrottled, 4 environments each).
    #[arg(long, default_value_t = 2)]
    pub workers: usize,
    /// Seconds of each raw phase.
    #[arg(long, default_value_t = 8.0)]
    pub raw_seconds: f64,
    /// Seconds of the fleet before its measurement window opens.
    #[arg(long, default_value_t = 5.0)]
    pub warmup_seconds: f64,
    /// Seconds of the fleet's measurement window.
    #[arg(long, default_value_t = 20.0)]
    pub seconds: f64,
    /// The workers' `--resend-after-ms`: a batch unacknowledged this long is sent again.
    #[arg(long, default_value_t = 2000)]
    pub resend_after_ms: u64,
    /// The learner's publish interval, ms.
    #[arg(long, default_value_t = 200)]
    pub publish_interval_ms: u64,
    /// `--json FILE`: the figures as one JSON object.
    #[command(flatten)]
    pub out: JsonOut,
}

/// A running phase's processes, killed when dropped.
struct Phase {
    dir: PathBuf,
    exe: PathBuf,
}

impl Phase {
    /// `snakectl <args>` in `host`, named `name`.
    fn run(&self, host: &Host, name: &str, args: &[String]) -> anyhow::Result<ChildProc> {
        host.spawn(name, &self.exe, args, &self.dir)
    }

    /// Stops `child` and returns its summary line.
    fn summary(&self, child: &mut ChildProc) -> anyhow::Result<Value> {
        let status = child.stop(CHILD_LIMIT);
        anyhow::ensure!(
            status.is_some_and(|s| s.success()),
            "{} did not exit cleanly ({status:?}); its log: {}",
            child.name,
            self.dir.join(format!("{}.log", child.name)).display()
        );
        child
            .last_json_line(|v| v["event"] == "summary")
            .ok_or_else(|| anyhow::anyhow!("no summary from {}", child.name))
    }
}

/// The JSON lines `child` printed.
fn json_lines(child: &ChildProc) -> Vec<Value> {
    let lines = child.stdout_lines();
    lines
        .iter()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect()
}

fn strings(args: &[&str]) -> Vec<String> {
    args.iter().map(|s| s.to_string()).collect()
}

/// `--fleet F --connect E --mode client`.
fn client(fleet: &str, endpoint: &str) -> Vec<String> {
    strings(&["--fleet", fleet, "--connect", endpoint, "--mode", "client"])
}

/// The wire size of a full grid batch of the sim worker, bytes.
fn batch_wire_bytes() -> anyhow::Result<usize> {
    let t = Transition::default();
    let stamp = BatchStamp {
        fleet: FLEET.into(),
        env_hash: 0,
        source: Source::Sim,
        worker_id: "w0".into(),
        run_id: 1,
    };
    let packed = PackedTransitions::from_transitions(&vec![t; WORKER_BATCH]);
    Ok(encode(&stamp.batch(0, 0, 0, packed))?.len())
}

/// Quantiles (ms) of `xs`: `{n, min, p50, p99, max}`.
fn quantiles(mut xs: Vec<f64>) -> Value {
    xs.sort_by(f64::total_cmp);
    json!({
        "n": xs.len(),
        "min_ms": xs.first(),
        "p50_ms": percentile(&xs, 0.5),
        "p99_ms": percentile(&xs, 0.99),
        "max_ms": xs.last(),
    })
}

/// Runs the three phases and reports.
pub(super) async fn run(args: &BenchFleetArgs) -> anyhow::Result<()> {
    let a = args.clone();
    let report = tokio::task::spawn_blocking(move || measure(&a)).await??;
    println!("{}", table(&report));
    args.out.write(&report)
}

/// The three phases (blocking: it waits on child processes).
fn measure(args: &BenchFleetArgs) -> anyhow::Result<Value> {
    anyhow::ensure!(
        args.workers >= 1 && args.seconds > 0.0 && args.raw_seconds > 0.0,
        "--workers, --seconds and --raw-seconds must be positive"
    );
    let dir = std::env::temp_dir().join(format!("bench-fleet-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir)?;
    let phase = Phase {
        dir: dir.clone(),
        exe: std::env::current_exe()?,
    };
    let mut lab = Lab::new(&format!("bf{}", std::process::id()))?;
    let hub = lab.host("hub", 1)?;
    let remote = lab.host("remote", 2)?;
    // A burst of 32 KiB and at most 100 ms of queue before tbf drops.
    remote.limit_rate(args.rate_kbit, 32 << 10, 100)?;
    let (direct, via_link) = (hub.endpoint(ROUTER_PORT), hub.endpoint(RELAY_PORT));
    let mut infra = vec![phase.run(
        &hub,
        "router",
        &strings(&[
            "router",
            "--fleet",
            FLEET,
            "--listen",
            &direct,
            "--insecure",
        ]),
    )?];
    let addr = |port: u16| format!("{}:{port}", hub.addr);
    let (delay, jitter) = (args.delay_ms.to_string(), args.jitter_ms.to_string());
    infra.push(phase.run(
        &hub,
        "relay",
        &strings(&[
            "relay",
            "--listen",
            &addr(RELAY_PORT),
            "--to",
            &addr(ROUTER_PORT),
            "--delay-ms",
            &delay,
            "--jitter-ms",
            &jitter,
        ]),
    )?);
    let batch_bytes = batch_wire_bytes()?;
    let raw_secs = format!("{}", args.raw_seconds);

    // 1 and 2: raw Zenoh, one direction each, a receiver up before its sender.
    let raw = |name: &str, from: (&Host, &str), to: (&Host, &str), bytes: usize, rate: &str| {
        let probe = format!("{name}-probe");
        let mut receive = strings(&["link-probe", "receive"]);
        receive.extend(client(&probe, to.1));
        let mut receiver = phase.run(to.0, &format!("{name}-receive"), &receive)?;
        std::thread::sleep(Duration::from_secs(2));
        let mut send = strings(&["link-probe", "send", "--bytes", &bytes.to_string()]);
        send.extend(strings(&["--rate", rate, "--seconds", &raw_secs]));
        send.extend(client(&probe, from.1));
        let mut sender = phase.run(from.0, &format!("{name}-send"), &send)?;
        let limit = Duration::from_secs_f64(args.raw_seconds) + CHILD_LIMIT;
        let status = sender.wait_or_kill(limit);
        anyhow::ensure!(
            status.is_some_and(|s| s.success()),
            "the {name} sender failed"
        );
        // What is still queued on the link arrives within the delay.
        std::thread::sleep(Duration::from_millis(500 + 2 * args.delay_ms));
        phase.summary(&mut receiver)
    };
    let delay_probe = raw(
        "delay",
        (&hub, &direct),
        (&remote, &via_link),
        64,
        PROBE_RATE,
    )?;
    let capacity = raw(
        "capacity",
        (&remote, &via_link),
        (&hub, &direct),
        batch_bytes,
        "0",
    )?;

    // 3: the fleet, on a light load and unthrottled.
    let light = fleet(&phase, &hub, &remote, args, "light", LIGHT_RATE)?;
    let saturated = fleet(&phase, &hub, &remote, args, "full", "0")?;
    drop(infra);
    drop(lab);
    let ingest_per_s = saturated.ingest_per_s;
    let ingest_bytes_per_s = ingest_per_s * batch_bytes as f64 / WORKER_BATCH as f64;
    let raw_bytes_per_s = capacity["bytes_per_s"].as_f64().unwrap_or(0.0);
    let ratio = |a: &Value, b: &Value| Some(a.as_f64()? / b.as_f64()?);
    let propagation = |run: &FleetRun| {
        let q = quantiles(run.ages.clone());
        json!({
            "worker_transitions_per_s": run.ingest_per_s / args.workers as f64,
            "p50_over_raw_p50": ratio(&q["p50_ms"], &delay_probe["delay_p50_ms"]),
            "p99_over_raw_p99": ratio(&q["p99_ms"], &delay_probe["delay_p99_ms"]),
            "quantiles": q,
        })
    };
    let report = json!({
        "link": {
            "delay_ms": args.delay_ms,
            "jitter_ms": args.jitter_ms,
            "uplink_kbit_s": args.rate_kbit,
            "uplink_bytes_s": args.rate_kbit as f64 * 1000.0 / 8.0,
        },
        "raw_delay": {
            "payload_bytes": 64,
            "messages": delay_probe["messages"],
            "p50_ms": delay_probe["delay_p50_ms"],
            "p99_ms": delay_probe["delay_p99_ms"],
            "min_ms": delay_probe["delay_min_ms"],
        },
        "raw_capacity": {
            "payload_bytes": batch_bytes,
            "messages": capacity["messages"],
            "bytes_per_s": raw_bytes_per_s,
            "share_of_uplink": raw_bytes_per_s / (args.rate_kbit as f64 * 125.0),
        },
        "policy_propagation": {
            "light_load": propagation(&light),
            "saturated_uplink": propagation(&saturated),
        },
        "ingest": {
            "workers": args.workers,
            "resend_after_ms": args.resend_after_ms,
            "window_s": saturated.window_s,
            "batches_resent": saturated.batches_resent,
            "transitions_per_s": ingest_per_s,
            "bytes_per_s": ingest_bytes_per_s,
            "bytes_per_transition": batch_bytes as f64 / WORKER_BATCH as f64,
            "share_of_raw": ingest_bytes_per_s / raw_bytes_per_s,
        },
    });
    let _ = std::fs::remove_dir_all(&dir);
    Ok(report)
}

/// What one fleet run measured.
struct FleetRun {
    /// Policy ages at the workers, ms.
    ages: Vec<f64>,
    /// The learner's sim transitions a second over the window.
    ingest_per_s: f64,
    /// The window, seconds (first to last policy issued in it).
    window_s: f64,
    /// Batches the workers resent (unacknowledged in time), over the whole run.
    batches_resent: u64,
}

/// The learner on the hub, a watcher beside it and `--workers` grid workers on the remote
/// host, each environment at `rate` steps a second (0: unthrottled), for the warmup and
/// the window; names prefixed with `name`.
fn fleet(
    phase: &Phase,
    hub: &Host,
    remote: &Host,
    args: &BenchFleetArgs,
    name: &str,
    rate: &str,
) -> anyhow::Result<FleetRun> {
    let (direct, via_link) = (hub.endpoint(ROUTER_PORT), hub.endpoint(RELAY_PORT));
    let state = phase.dir.join(format!("{name}-learner-state"));
    let state = state.display().to_string();
    let publish = args.publish_interval_ms.to_string();
    let mut learner_args = strings(&["learner", "--env", "grid", "--id", "learner"]);
    learner_args.extend(client(FLEET, &direct));
    learner_args.extend(strings(&[
        "--state-dir",
        &state,
        "--publish-interval-ms",
        &publish,
    ]));
    let mut learner = phase.run(hub, &format!("{name}-learner"), &learner_args)?;
    let mut watch = strings(&["watch", "policy", "--json"]);
    watch.extend(client(FLEET, &direct));
    let mut watcher = phase.run(hub, &format!("{name}-watcher"), &watch)?;
    let mut workers = Vec::new();
    for i in 0..args.workers {
        let id = format!("w{i}");
        let seed = i.to_string();
        let mut a = strings(&["sim-worker", "--env", "grid", "--id", &id, "--seed", &seed]);
        let resend = args.resend_after_ms.to_string();
        a.extend(strings(&[
            "--rate",
            rate,
            "--envs",
            "4",
            "--resend-after-ms",
            &resend,
        ]));
        a.extend(client(FLEET, &via_link));
        workers.push(phase.run(remote, &format!("{name}-{id}"), &a)?);
    }
    let started = Instant::now();
    let run_for = Duration::from_secs_f64(args.warmup_seconds + args.seconds);
    while started.elapsed() < run_for {
        for c in workers.iter_mut().chain([&mut learner, &mut watcher]) {
            anyhow::ensure!(c.exited().is_none(), "{} exited early", c.name);
        }
        std::thread::sleep(Duration::from_millis(200));
    }
    let closes = keyexprs::unix_ms();
    let opens = closes - (args.seconds * 1e3) as u64;
    let mut batches_resent = 0;
    for w in &mut workers {
        batches_resent += phase.summary(w)?["batches_resent"].as_u64().unwrap_or(0);
    }
    watcher.stop(CHILD_LIMIT);
    phase.summary(&mut learner)?;

    // Every policy a worker switched to, but its first (asked for at start, issued before
    // it asked).
    let mut ages = Vec::new();
    for w in &workers {
        let seen = json_lines(w);
        let policies = seen.iter().filter(|v| v["event"] == "policy").skip(1);
        ages.extend(policies.filter_map(|v| v["age_ms"].as_f64()));
    }
    // Sim transitions between the first and last policy issued in the window.
    let window: Vec<(f64, f64)> = json_lines(&watcher)
        .iter()
        .filter_map(|p| {
            Some((
                p["issued_at_unix_ms"].as_u64()?,
                p["sim_transitions"].as_f64()?,
            ))
        })
        .filter(|(at, _)| (opens..=closes).contains(at))
        .map(|(at, n)| (at as f64 / 1e3, n))
        .collect();
    anyhow::ensure!(
        window.len() >= 2,
        "fewer than two policies in the window (logs: {})",
        phase.dir.display()
    );
    let ((t0, n0), (t1, n1)) = (window[0], window[window.len() - 1]);
    Ok(FleetRun {
        ages,
        ingest_per_s: (n1 - n0) / (t1 - t0),
        window_s: t1 - t0,
        batches_resent,
    })
}

/// The report as a table.
fn table(r: &Value) -> String {
    let f = |v: &Value| v.as_f64().map_or("-".to_owned(), |x| format!("{x:.1}"));
    let share = |v: &Value| v.as_f64().map_or("-".to_owned(), |x| format!("{x:.2}"));
    let (l, d, c, p, i) = (
        &r["link"],
        &r["raw_delay"],
        &r["raw_capacity"],
        &r["policy_propagation"],
        &r["ingest"],
    );
    let (lq, sq) = (
        &p["light_load"]["quantiles"],
        &p["saturated_uplink"]["quantiles"],
    );
    format!(
        "link: {} ± {} ms one way, uplink {} kbit/s\n\
         | what | p50 ms | p99 ms | min ms |\n|---|---|---|---|\n\
         | raw Zenoh, 64 B, hub -> remote | {} | {} | {} |\n\
         | policy, learner -> remote worker, light load ({} policies) | {} | {} | {} |\n\
         | policy, learner -> remote worker, uplink saturated ({} policies) | {} | {} | {} |\n\
         | what | bytes/s | share |\n|---|---|---|\n\
         | raw Zenoh, {} B payloads, remote -> hub | {} | {} of the uplink |\n\
         | learner ingest, {} workers ({} transitions/s) | {} | {} of raw |",
        l["delay_ms"],
        l["jitter_ms"],
        l["uplink_kbit_s"],
        f(&d["p50_ms"]),
        f(&d["p99_ms"]),
        f(&d["min_ms"]),
        lq["n"],
        f(&lq["p50_ms"]),
        f(&lq["p99_ms"]),
        f(&lq["min_ms"]),
        sq["n"],
        f(&sq["p50_ms"]),
        f(&sq["p99_ms"]),
        f(&sq["min_ms"]),
        c["payload_bytes"],
        f(&c["bytes_per_s"]),
        share(&c["share_of_uplink"]),
        i["workers"],
        f(&i["transitions_per_s"]),
        f(&i["bytes_per_s"]),
        share(&i["share_of_raw"]),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_full_grid_batch_is_25_bytes_a_transition_plus_its_header() {
        let bytes = batch_wire_bytes().unwrap();
        assert!(
            bytes > 25 * WORKER_BATCH && bytes < 25 * WORKER_BATCH + 200,
            "{bytes}"
        );
    }

    #[test]
    fn quantiles_name_the_median_and_the_tail() {
        let q = quantiles((1..=100).rev().map(f64::from).collect());
        assert_eq!(q["n"], 100);
        assert_eq!(q["min_ms"], 1.0);
        assert_eq!(q["p50_ms"], 51.0);
        assert_eq!(q["p99_ms"], 99.0);
        assert_eq!(q["max_ms"], 100.0);
    }
}
