//! `bench-bridge`: the bridge's figures on this machine, against a real learner on loopback.
//!
//! Spawns `learner --env snake` (and a short `sim-worker` for its first policy) from the
//! bridge's own target directory, runs an in-process bridge on the virtual robot at 60 Hz
//! real time for `--seconds`, and reports: control-loop period jitter (p50/p99/max of
//! |period - 16.667 ms|), the bridge process's CPU use (user + system time over wall time,
//! in % of one core; the bench's own two subscribers are included), and the time from a real
//! batch leaving the bridge (seen on the wire by this process) to the first published
//! policy whose `real_transitions` covers it. Then `--estop-rounds` e-stops on `cmd/estop`,
//! each landed at another point of the control period while the robot acts: the time from
//! the put to the instant the virtual valves vented (the robot's valve probe), against the
//! bound of one control period.

use agents::experiment::percentile;
use clap::Parser;
use keyexprs::runtime::{free_port, ChildProc, Mode, ZenohArgs};
use keyexprs::{decode, EStop, FleetKeys, Policy, SafetyState, Source, TransitionBatch};
use robot_bridge::config::{HardwareConfig, VirtualConfig};
use robot_bridge::{Bridge, BridgeConfig};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Benchmarks the robot bridge: 60 Hz loop jitter, CPU, transition-to-policy latency,
/// e-stop latency.
#[derive(Parser)]
#[command(name = "bench-bridge", version, about)]
struct Cli {
    /// Seconds of bridge operation measured.
    #[arg(long, default_value_t = 30.0)]
    seconds: f64,
    /// E-stops measured after that (engaged on `cmd/estop`, then released).
    #[arg(long, default_value_t = 30)]
    estop_rounds: u32,
    /// Write the figures as one JSON object to this file.
    #[arg(long, value_name = "PATH")]
    json: Option<PathBuf>,
}

/// The figures.
#[derive(Debug, Serialize)]
struct Figures {
    seconds: f64,
    control_hz: f64,
    ticks: u64,
    jitter_p50_us: f64,
    jitter_p99_us: f64,
    jitter_max_us: f64,
    overruns: u64,
    cpu_percent_of_one_core: f64,
    real_transitions: u64,
    latency_samples: usize,
    transition_to_policy_p50_ms: f64,
    transition_to_policy_max_ms: f64,
    estop_rounds: usize,
    estop_p50_ms: f64,
    estop_max_ms: f64,
    control_period_ms: f64,
    estops_within_one_period: usize,
}

fn sibling(name: &str) -> anyhow::Result<PathBuf> {
    let exe = std::env::current_exe()?;
    let p = exe.parent().unwrap_or(Path::new(".")).join(name);
    anyhow::ensure!(
        p.exists(),
        "{} missing: cargo build --release -p learner -p sim",
        p.display()
    );
    Ok(p)
}

/// User + system CPU seconds of this process (from /proc/self/stat).
fn cpu_seconds() -> anyhow::Result<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat")?;
    let after = stat.rsplit_once(')').map(|x| x.1).unwrap_or("");
    let f: Vec<&str> = after.split_whitespace().collect();
    let ticks: f64 = f[11].parse::<f64>()? + f[12].parse::<f64>()?;
    // SAFETY: sysconf has no preconditions.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) } as f64;
    Ok(ticks / hz)
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    keyexprs::runtime::init_logging("warn");
    let cli = Cli::parse();
    let fleet = "bench";
    let endpoint = format!("tcp/127.0.0.1:{}", free_port()?);
    let dir = std::env::temp_dir().join(format!("bench-bridge-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir)?;
    // This process is the router (the lab's, on loopback): every node is its client, so it
    // sees every batch and policy on the wire.
    let session = ZenohArgs::router_on(fleet, &endpoint)
        .open()
        .await
        .map_err(anyhow::Error::from_boxed)?;
    let mut learner_args = ZenohArgs::client_of(fleet, &endpoint).to_cli();
    learner_args.extend(
        [
            "--env",
            "snake",
            "--publish-interval-ms",
            "50",
            "--ack-interval-ms",
            "100",
        ]
        .map(str::to_owned),
    );
    // Its output goes to files in `dir`.
    let _learner = ChildProc::spawn("learner", &sibling("learner")?, &learner_args, &dir)?;
    std::thread::sleep(Duration::from_millis(700));
    let status = Command::new(sibling("sim-worker")?)
        .args(["--fleet", fleet, "--env", "snake", "--connect", &endpoint])
        .args([
            "--envs",
            "1",
            "--rate",
            "30",
            "--duration",
            "2",
            "--id",
            "w0",
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()?;
    anyhow::ensure!(status.success(), "the warm-up sim worker failed");

    let keys = FleetKeys::new(fleet)?;
    let sent: Arc<Mutex<Vec<(u64, Instant)>>> = Arc::default();
    let policies: Arc<Mutex<Vec<(u64, Instant)>>> = Arc::default();
    let _s1 = {
        let sent = sent.clone();
        let total = Arc::new(Mutex::new(0u64));
        session
            .declare_subscriber(keys.transitions(Source::Real, "pi")?)
            .callback(move |s| {
                if let Ok(b) = decode::<TransitionBatch>(&s.payload().to_bytes()) {
                    let mut t = total.lock().unwrap_or_else(|e| e.into_inner());
                    *t += b.transitions.len() as u64;
                    sent.lock()
                        .unwrap_or_else(|e| e.into_inner())
                        .push((*t, Instant::now()));
                }
            })
            .await
            .map_err(anyhow::Error::from_boxed)?
    };
    let _s2 = {
        let policies = policies.clone();
        session
            .declare_subscriber(keys.policy())
            .callback(move |s| {
                if let Ok(p) = decode::<Policy>(&s.payload().to_bytes()) {
                    policies
                        .lock()
                        .unwrap_or_else(|e| e.into_inner())
                        .push((p.real_transitions, Instant::now()));
                }
            })
            .await
            .map_err(anyhow::Error::from_boxed)?
    };

    let mut cfg = BridgeConfig::default();
    cfg.journal.dir = dir.join("journal");
    cfg.policy_max_age_s = 3600.0;
    cfg.hardware = HardwareConfig::Virtual(VirtualConfig::default());
    let zargs = ZenohArgs {
        mode: Some(Mode::Client),
        ..ZenohArgs::connecting_to(fleet, &endpoint)
    };
    let bridge = Bridge::start(cfg.clone(), &zargs, Duration::from_secs(3)).await?;
    let cpu0 = cpu_seconds()?;
    let t0 = Instant::now();
    tokio::time::sleep(Duration::from_secs_f64(cli.seconds)).await;
    let wall = t0.elapsed().as_secs_f64();
    let cpu = cpu_seconds()? - cpu0;
    let st = bridge.status();
    let period = Duration::from_secs_f64(1.0 / cfg.control_hz);
    let estop = estop_latencies(&bridge, &session, &keys, cli.estop_rounds, period).await?;
    let summary = bridge.shutdown().await?;
    tokio::time::sleep(Duration::from_millis(500)).await;

    let sent = sent.lock().unwrap_or_else(|e| e.into_inner()).clone();
    let policies = policies.lock().unwrap_or_else(|e| e.into_inner()).clone();
    let mut lat: Vec<f64> = sent
        .iter()
        .filter_map(|&(count, at)| {
            policies
                .iter()
                .find(|&&(real, pt)| real >= count && pt >= at)
                .map(|&(_, pt)| (pt - at).as_secs_f64() * 1e3)
        })
        .collect();
    lat.sort_by(f64::total_cmp);
    let j = summary.stats.jitter;
    let f = Figures {
        seconds: wall,
        control_hz: cfg.control_hz,
        ticks: j.samples,
        jitter_p50_us: j.p50_us,
        jitter_p99_us: j.p99_us,
        jitter_max_us: j.max_us,
        overruns: j.overruns,
        cpu_percent_of_one_core: 100.0 * cpu / wall,
        real_transitions: st.transitions,
        latency_samples: lat.len(),
        transition_to_policy_p50_ms: percentile(&lat, 0.5).unwrap_or(f64::NAN),
        transition_to_policy_max_ms: lat.iter().copied().fold(f64::NAN, f64::max),
        estop_rounds: estop.len(),
        estop_p50_ms: percentile(&estop, 0.5).unwrap_or(f64::NAN),
        estop_max_ms: estop.iter().copied().fold(f64::NAN, f64::max),
        control_period_ms: period.as_secs_f64() * 1e3,
        estops_within_one_period: estop
            .iter()
            .filter(|&&ms| ms < period.as_secs_f64() * 1e3)
            .count(),
    };
    println!(
        "bench-bridge: {:.1} s at {} Hz on the virtual robot",
        f.seconds, f.control_hz
    );
    println!(
        "  period jitter |T - 16.667 ms|: p50 {:.1} us, p99 {:.1} us, max {:.1} us ({} ticks in window, {} overruns)",
        f.jitter_p50_us, f.jitter_p99_us, f.jitter_max_us, f.ticks, f.overruns
    );
    println!(
        "  bridge CPU: {:.1} % of one core",
        f.cpu_percent_of_one_core
    );
    println!(
        "  transition -> policy on loopback: p50 {:.1} ms, max {:.1} ms over {} batches ({} real transitions)",
        f.transition_to_policy_p50_ms, f.transition_to_policy_max_ms, f.latency_samples, f.real_transitions
    );
    println!(
        "  e-stop on cmd/estop -> valves vented: p50 {:.2} ms, max {:.2} ms; {} of {} within one period ({:.2} ms)",
        f.estop_p50_ms, f.estop_max_ms, f.estops_within_one_period, f.estop_rounds, f.control_period_ms
    );
    if let Some(p) = cli.json {
        std::fs::write(&p, serde_json::to_vec_pretty(&f)?)?;
    }
    session.close().await.map_err(anyhow::Error::from_boxed)?;
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}

/// `rounds` e-stops on `cmd/estop` while the robot acts, each put at another offset into
/// the control period `period`: ms from the put to the valves' venting, sorted. Each is released
/// before the next.
async fn estop_latencies(
    bridge: &Bridge,
    session: &zenoh::Session,
    keys: &FleetKeys,
    rounds: u32,
    period: Duration,
) -> anyhow::Result<Vec<f64>> {
    let probe = bridge
        .probe()
        .ok_or_else(|| anyhow::anyhow!("the virtual robot has no valve probe"))?
        .clone();
    let publisher = session
        .declare_publisher(keys.estop("bench")?)
        .await
        .map_err(anyhow::Error::from_boxed)?;
    let message =
        |engage: bool| serde_json::to_vec(&EStop::command(engage, "bench", "bench-bridge"));
    let step = period / rounds.max(1);
    let mut latencies = Vec::new();
    for round in 0..rounds {
        until("the robot to act with open valves", || {
            bridge.status().safety.state == SafetyState::Acting && probe.vented_since().is_none()
        })
        .await?;
        tokio::time::sleep(step * round).await;
        let sent = Instant::now();
        publisher
            .put(message(true)?)
            .await
            .map_err(anyhow::Error::from_boxed)?;
        until("the valves to vent", || probe.vented_since().is_some()).await?;
        let vented = probe.vented_since().unwrap_or(sent);
        latencies.push(vented.saturating_duration_since(sent).as_secs_f64() * 1e3);
        publisher
            .put(message(false)?)
            .await
            .map_err(anyhow::Error::from_boxed)?;
    }
    latencies.sort_by(f64::total_cmp);
    Ok(latencies)
}

/// Polls `done` every 2 ms for up to 10 s.
async fn until(what: &str, mut done: impl FnMut() -> bool) -> anyhow::Result<()> {
    let deadline = Instant::now() + Duration::from_secs(10);
    while !done() {
        anyhow::ensure!(Instant::now() < deadline, "timed out waiting for {what}");
        tokio::time::sleep(Duration::from_millis(2)).await;
    }
    Ok(())
}
