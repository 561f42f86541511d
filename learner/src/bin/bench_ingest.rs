//! `bench-ingest`: the learner's ingestion rate over loopback Zenoh, against raw Zenoh, with
//! the policy propagation latency and the learner's memory over a soak (issue 3).
//!
//! Phases, all on 127.0.0.1 with explicit endpoints on free ports and multicast scouting off:
//!
//! 1. **ingest core**: [`Ingestor::ingest`] alone on pre-encoded payloads, in this process
//!    (decode, validate, de-duplicate, fold; no transport).
//! 2. **learner soak**: the real learner node ([`learner::run`], SC-Rmax by default, EM and
//!    planning on its own cadence) in a child process (this binary re-run as `learner`),
//!    fed by `--workers` Zenoh sessions that each publish `TransitionBatch`es of `--batch`
//!    grid transitions with their own run id and consecutive sequence numbers. A worker keeps
//!    at most `--window` unacknowledged batches in flight (the learner's acks are the flow
//!    control, so its queue stays bounded while it is saturated). The rate is read from the
//!    learner's own stats (transitions folded over its uptime) after `--warmup-seconds`.
//!    Every worker also subscribes to the policy: the learner's session timestamps each put
//!    (Zenoh HLC, same host so clocks agree), and the worker takes `now - timestamp` once the
//!    policy is decoded. The learner's VmRSS is read from `/proc/<pid>/status`.
//! 3. **raw Zenoh**: the same workers publish the same payloads, unthrottled, to a child
//!    process whose subscriber only counts messages and bytes.
//!
//! Prints a table; `--json PATH` writes one JSON object.

use anyhow::{bail, ensure, Context};
use clap::{Args, Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use keyexprs::{Ack, FleetKeys, LearnerStats, PackedTransitions, Policy, Role, SCHEMA_VERSION, Source, TransitionBatch, WireMessage, decode, encode, from_json, to_json};
use keyexprs::runtime::ZenohArgs;
use learner::{IngestConfig, IngestOutcome, Ingestor, LearnerArgs};
use serde::{Deserialize, Serialize};
use serde_json::json;
use agents::envs::EnvArgs;
use std::borrow::Cow;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant, SystemTime};
use zenoh::qos::CongestionControl;
use zenoh::{Session, Wait};

/// The bar for learner ingestion, transitions/s.
const BAR_TRANSITIONS_PER_S: f64 = 10_000_000.0;
/// The fleet of every bench node.
const FLEET: &str = "bench";
/// The node id of the learner child.
const LEARNER_ID: &str = "learner";
/// The node id of the raw-Zenoh sink child.
const RAW_SINK_ID: &str = "raw-sink";
/// Distinct pre-built batches each worker cycles through.
const POOL_BATCHES: usize = 16;
/// Bound on waiting for a child to come up, drain, or stop.
const CHILD_TIMEOUT: Duration = Duration::from_secs(30);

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
struct BenchArgs {
    /// Write the figures as one JSON object here.
    #[arg(long, value_name = "PATH")]
    json: Option<PathBuf>,
    /// Length of the learner soak, minutes (the soak: 10).
    #[arg(long, default_value_t = 0.25)]
    minutes: f64,
    /// Publishing workers (each its own Zenoh session).
    #[arg(long, default_value_t = 4)]
    workers: usize,
    /// Transitions per batch (680: an 8 KiB payload).
    #[arg(long, default_value_t = 680)]
    batch: usize,
    /// Unacknowledged batches a worker keeps in flight to the learner.
    #[arg(long, default_value_t = 256)]
    window: u64,
    /// The learner's ack cadence, ms (the workers' flow control).
    #[arg(long, default_value_t = 5)]
    ack_interval_ms: u64,
    /// Seconds of load before the measurement window of each phase opens.
    #[arg(long, default_value_t = 2.0)]
    warmup_seconds: f64,
    /// Length of the raw-Zenoh measurement, seconds.
    #[arg(long, default_value_t = 5.0)]
    raw_seconds: f64,
    /// Length of the in-process ingest-core measurement, seconds of ingest time.
    #[arg(long, default_value_t = 1.0)]
    core_seconds: f64,
}

/// Options of the raw-Zenoh sink child.
#[derive(Args)]
struct RawSinkArgs {
    #[command(flatten)]
    zenoh: ZenohArgs,
    /// Publish the counts this often, ms.
    #[arg(long, default_value_t = 250)]
    stats_interval_ms: u64,
    /// Exit after this many seconds (a backstop; the bench kills it earlier).
    #[arg(long)]
    duration: f64,
}

/// What the raw sink publishes on `stats/watcher/raw-sink`.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
struct RawCounts {
    uptime_s: f64,
    messages: u64,
    bytes: u64,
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

/// The raw-Zenoh sink: counts what arrives on `transitions/**`, publishes the counts.
async fn raw_sink(args: RawSinkArgs) -> anyhow::Result<()> {
    let keys = FleetKeys::new(&args.zenoh.fleet)?;
    let session = args.zenoh.open().await.map_err(anyhow::Error::from_boxed)?;
    let counts = Arc::new((AtomicU64::new(0), AtomicU64::new(0)));
    let c = counts.clone();
    let _sub = session
        .declare_subscriber(keys.all_transitions())
        .callback(move |s| {
            c.0.fetch_add(1, Ordering::Relaxed);
            c.1.fetch_add(s.payload().len() as u64, Ordering::Relaxed);
        })
        .await
        .map_err(anyhow::Error::from_boxed)?;
    let _token = session
        .liveliness()
        .declare_token(keys.alive(Role::Watcher, RAW_SINK_ID)?)
        .await
        .map_err(anyhow::Error::from_boxed)?;
    let key = keys.stats(Role::Watcher, RAW_SINK_ID)?;
    let started = Instant::now();
    while started.elapsed().as_secs_f64() < args.duration {
        tokio::time::sleep(Duration::from_millis(args.stats_interval_ms.max(10))).await;
        let now = RawCounts {
            uptime_s: started.elapsed().as_secs_f64(),
            messages: counts.0.load(Ordering::Relaxed),
            bytes: counts.1.load(Ordering::Relaxed),
        };
        session
            .put(&key, to_json(&now)?)
            .await
            .map_err(anyhow::Error::from_boxed)?;
    }
    session.close().await.map_err(anyhow::Error::from_boxed)?;
    Ok(())
}

/// A child process of this binary; SIGKILLed and reaped on drop if still running.
struct ChildProc(Child);

impl ChildProc {
    fn spawn(args: &[String]) -> anyhow::Result<Self> {
        let exe = std::env::current_exe().context("locating this binary")?;
        let child = Command::new(exe)
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .context("spawning a child")?;
        Ok(ChildProc(child))
    }

    fn pid(&self) -> u32 {
        self.0.id()
    }

    /// SIGTERM, a bounded wait, and what it printed on stdout.
    fn terminate(mut self) -> anyhow::Result<String> {
        // SAFETY: kill(2) on the pid of a child we spawned and have not reaped.
        unsafe { libc::kill(self.0.id() as libc::pid_t, libc::SIGTERM) };
        let deadline = Instant::now() + CHILD_TIMEOUT;
        let status = loop {
            if let Some(s) = self.0.try_wait()? {
                break s;
            }
            ensure!(
                Instant::now() < deadline,
                "child did not stop within {CHILD_TIMEOUT:?}"
            );
            std::thread::sleep(Duration::from_millis(20));
        };
        let mut out = String::new();
        if let Some(mut stdout) = self.0.stdout.take() {
            stdout.read_to_string(&mut out)?;
        }
        ensure!(status.success(), "child exited with {status}");
        Ok(out)
    }
}

impl Drop for ChildProc {
    fn drop(&mut self) {
        if let Ok(None) = self.0.try_wait() {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
}

/// A temporary directory removed on drop.
struct TempDir(PathBuf);

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// A free TCP port on 127.0.0.1 (the stable API cannot read back an OS-assigned one; the
/// race until the child binds it is tolerated).
fn free_endpoint() -> anyhow::Result<String> {
    let port = std::net::TcpListener::bind("127.0.0.1:0")?
        .local_addr()?
        .port();
    Ok(format!("tcp/127.0.0.1:{port}"))
}

/// VmRSS of process `pid`, MiB.
fn rss_mb(pid: u32) -> anyhow::Result<f64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status"))?;
    let kb: f64 = status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        .context("no VmRSS line")?;
    Ok(kb / 1024.0)
}

/// Latencies in 1 us buckets up to 100 ms (the last bucket holds anything slower): quantiles
/// to 1 us over a soak of any length in fixed memory.
struct LatencyHistogram {
    counts: Vec<u64>,
    n: u64,
    max_ms: f64,
}

impl LatencyHistogram {
    const BUCKETS: usize = 100_000;

    fn new() -> Self {
        LatencyHistogram {
            counts: vec![0; Self::BUCKETS],
            n: 0,
            max_ms: 0.0,
        }
    }

    fn add(&mut self, ms: f64) {
        let us = (ms * 1e3).max(0.0) as usize;
        self.counts[us.min(Self::BUCKETS - 1)] += 1;
        self.n += 1;
        self.max_ms = self.max_ms.max(ms);
    }

    /// The `q`-quantile (nearest rank), as the upper edge of its bucket, ms.
    fn quantile(&self, q: f64) -> f64 {
        let rank = ((q * self.n as f64).ceil() as u64).max(1);
        let mut seen = 0;
        for (us, &c) in self.counts.iter().enumerate() {
            seen += c;
            if seen >= rank {
                return ((us + 1) as f64 * 1e-3).min(self.max_ms);
            }
        }
        f64::NAN
    }
}

/// What every worker of a phase shares with the bench.
struct Probe {
    /// Policy propagation latencies seen while `recording`.
    latencies: Mutex<LatencyHistogram>,
    /// Policies without a Zenoh timestamp (timestamping off on the publisher).
    untimestamped: AtomicU64,
    recording: AtomicBool,
    stop: AtomicBool,
}

impl Probe {
    fn new() -> Self {
        Probe {
            latencies: Mutex::new(LatencyHistogram::new()),
            untimestamped: AtomicU64::new(0),
            recording: AtomicBool::new(false),
            stop: AtomicBool::new(false),
        }
    }
}

/// One publishing worker: its session, its batches, and what it hears back.
struct Worker {
    id: String,
    session: Session,
    run_id: u64,
    pool: Vec<PackedTransitions<'static>>,
    env_hash: u64,
    /// First sequence number not yet acknowledged by the learner.
    acked_next: Arc<AtomicU64>,
    /// The newest policy version received.
    policy_version: Arc<AtomicU64>,
    _subscribers: Vec<zenoh::pubsub::Subscriber<()>>,
}

impl Worker {
    /// Opens worker `index`'s session to `endpoint` and subscribes to its acks and the policy.
    async fn open(
        index: usize,
        endpoint: &str,
        batch: usize,
        env_hash: u64,
        probe: &Arc<Probe>,
    ) -> anyhow::Result<Worker> {
        let id = format!("bench-w{index}");
        let keys = FleetKeys::new(FLEET)?;
        let session = ZenohArgs::connecting_to(FLEET, endpoint)
            .open()
            .await
            .map_err(anyhow::Error::from_boxed)?;
        let run_id = keyexprs::new_run_id();
        let acked_next = Arc::new(AtomicU64::new(0));
        let policy_version = Arc::new(AtomicU64::new(0));
        let acks = {
            let acked_next = acked_next.clone();
            session
                .declare_subscriber(keys.ack(&id)?)
                .callback(move |s| {
                    if let Ok(ack) = decode::<Ack>(&s.payload().to_bytes()) {
                        for r in ack.runs.iter().filter(|r| r.run_id == run_id) {
                            acked_next.fetch_max(r.highest_contiguous_seq + 1, Ordering::AcqRel);
                        }
                    }
                })
                .await
                .map_err(anyhow::Error::from_boxed)?
        };
        let policies = {
            let (probe, policy_version) = (probe.clone(), policy_version.clone());
            session
                .declare_subscriber(keys.policy())
                .callback(move |s| {
                    let Ok(p) = decode::<Policy>(&s.payload().to_bytes()) else {
                        return;
                    };
                    policy_version.fetch_max(p.version, Ordering::AcqRel);
                    let Some(ts) = s.timestamp() else {
                        probe.untimestamped.fetch_add(1, Ordering::Relaxed);
                        return;
                    };
                    let sent = ts.get_time().to_system_time();
                    let ms = SystemTime::now()
                        .duration_since(sent)
                        .map_or(0.0, |d| d.as_secs_f64() * 1e3);
                    if probe.recording.load(Ordering::Acquire) {
                        probe
                            .latencies
                            .lock()
                            .unwrap_or_else(|e| e.into_inner())
                            .add(ms);
                    }
                })
                .await
                .map_err(anyhow::Error::from_boxed)?
        };
        Ok(Worker {
            pool: grid_batches(index as u64, batch)?,
            id,
            session,
            run_id,
            env_hash,
            acked_next,
            policy_version,
            _subscribers: vec![acks, policies],
        })
    }

    /// Publishes batches until `probe.stop`, keeping at most `window` unacknowledged ones in
    /// flight when given. Returns the transitions published.
    fn publish(&self, window: Option<u64>, probe: &Probe) -> anyhow::Result<u64> {
        let keys = FleetKeys::new(FLEET)?;
        let publisher = self
            .session
            .declare_publisher(keys.transitions(Source::Sim, &self.id)?)
            .congestion_control(CongestionControl::Block)
            .encoding(TransitionBatch::ENCODING)
            .wait()
            .map_err(anyhow::Error::from_boxed)?;
        let deadline = Instant::now() + CHILD_TIMEOUT;
        while !publisher
            .matching_status()
            .wait()
            .map_err(anyhow::Error::from_boxed)?
            .matching()
        {
            ensure!(
                Instant::now() < deadline,
                "{}: no subscriber matched",
                self.id
            );
            std::thread::sleep(Duration::from_millis(10));
        }
        let (mut seq, mut sent) = (0u64, 0u64);
        while !probe.stop.load(Ordering::Acquire) {
            let acked = self.acked_next.load(Ordering::Acquire);
            if window.is_some_and(|w| seq >= acked + w) {
                std::thread::sleep(Duration::from_micros(200));
                continue;
            }
            let transitions = &self.pool[seq as usize % self.pool.len()];
            let payload = encode(&TransitionBatch {
                schema_version: SCHEMA_VERSION,
                fleet: Cow::Borrowed(FLEET),
                env_hash: self.env_hash,
                source: Source::Sim,
                worker_id: Cow::Borrowed(&self.id),
                run_id: self.run_id,
                seq,
                low_water: acked,
                policy_version: self.policy_version.load(Ordering::Acquire),
                transitions: transitions.view(),
            })?;
            publisher
                .put(payload)
                .wait()
                .map_err(anyhow::Error::from_boxed)?;
            seq += 1;
            sent += transitions.len() as u64;
        }
        Ok(sent)
    }
}

/// [`POOL_BATCHES`] batches of `n` transitions stepped on the fleet's grid (noise seed
/// `seed`), actions cycling.
fn grid_batches(seed: u64, n: usize) -> anyhow::Result<Vec<PackedTransitions<'static>>> {
    let env_args = EnvArgs::default();
    let n_actions = env_args.spec()?.ram.spec().n_actions;
    let mut env = env_args.instance(seed)?;
    let mut i = 0usize;
    Ok((0..POOL_BATCHES)
        .map(|_| {
            let mut p = PackedTransitions::with_capacity(n);
            for _ in 0..n {
                p.push(&env.step(((i / 3) % n_actions) as u16).transition);
                i += 1;
            }
            p
        })
        .collect())
}

/// Opens `n` workers connected to `endpoint`.
async fn open_workers(
    n: usize,
    endpoint: &str,
    batch: usize,
    env_hash: u64,
    probe: &Arc<Probe>,
) -> anyhow::Result<Vec<Arc<Worker>>> {
    let mut out = Vec::with_capacity(n);
    for i in 0..n {
        out.push(Arc::new(
            Worker::open(i, endpoint, batch, env_hash, probe).await?,
        ));
    }
    Ok(out)
}

/// Runs [`Worker::publish`] of every worker on its own thread.
fn start_publishing(
    workers: &[Arc<Worker>],
    window: Option<u64>,
    probe: &Arc<Probe>,
) -> Vec<std::thread::JoinHandle<anyhow::Result<u64>>> {
    workers
        .iter()
        .map(|w| {
            let (w, probe) = (w.clone(), probe.clone());
            std::thread::spawn(move || w.publish(window, &probe))
        })
        .collect()
}

/// Stops the publishers and sums what they sent.
fn stop_publishing(
    probe: &Probe,
    threads: Vec<std::thread::JoinHandle<anyhow::Result<u64>>>,
) -> anyhow::Result<u64> {
    probe.stop.store(true, Ordering::Release);
    let mut total = 0;
    for t in threads {
        total += t
            .join()
            .map_err(|_| anyhow::anyhow!("a worker thread panicked"))??;
    }
    Ok(total)
}

/// Closes the workers' sessions (after [`stop_publishing`]).
async fn close_workers(workers: Vec<Arc<Worker>>) -> anyhow::Result<()> {
    for w in workers {
        let w = Arc::into_inner(w).context("worker still shared")?;
        w.session.close().await.map_err(anyhow::Error::from_boxed)?;
    }
    Ok(())
}

/// Waits (bounded) until the liveliness token `key` is visible from `session`.
async fn wait_alive(session: &Session, key: &str) -> anyhow::Result<()> {
    let deadline = Instant::now() + CHILD_TIMEOUT;
    loop {
        let replies = session
            .liveliness()
            .get(key)
            .timeout(Duration::from_millis(300))
            .await
            .map_err(anyhow::Error::from_boxed)?;
        if replies.recv_async().await.is_ok() {
            return Ok(());
        }
        ensure!(Instant::now() < deadline, "{key} never came up");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// Receives the next message on `sub` that decodes as JSON `T` (bounded).
async fn next_json<T: for<'a> Deserialize<'a>>(
    sub: &zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
) -> anyhow::Result<T> {
    let deadline = Instant::now() + Duration::from_secs(5);
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        ensure!(!left.is_zero(), "no stats for 5 s");
        if let Ok(Ok(s)) = tokio::time::timeout(left, sub.recv_async()).await {
            if let Ok(v) = from_json(&s.payload().to_bytes()) {
                return Ok(v);
            }
        }
    }
}

/// Phase 1: [`Ingestor::ingest`] alone, transitions per second of ingest time.
fn ingest_core(batch: usize, env_hash: u64, seconds: f64) -> anyhow::Result<f64> {
    let spec = *EnvArgs::default().spec()?.ram.spec();
    let mut ingestor = Ingestor::new(IngestConfig {
        fleet: FLEET.to_owned(),
        env_hash,
        spec,
    });
    let pool = grid_batches(99, batch)?;
    let (mut folded, mut busy, mut run_id) = (0u64, Duration::ZERO, 0u64);
    while busy.as_secs_f64() < seconds {
        run_id += 1;
        // 1024 fresh payloads (8 MiB at 680 transitions): more than the caches hold, as
        // payloads fresh off the network are.
        let payloads = (0..1024u64)
            .map(|seq| {
                encode(&TransitionBatch {
                    schema_version: SCHEMA_VERSION,
                    fleet: Cow::Borrowed(FLEET),
                    env_hash,
                    source: Source::Sim,
                    worker_id: Cow::Borrowed("core"),
                    run_id,
                    seq,
                    low_water: seq,
                    policy_version: 0,
                    transitions: pool[seq as usize % pool.len()].view(),
                })
            })
            .collect::<Result<Vec<_>, _>>()?;
        let started = Instant::now();
        for p in &payloads {
            match ingestor.ingest(p)? {
                IngestOutcome::Folded { transitions, .. } => folded += transitions as u64,
                IngestOutcome::Duplicate => bail!("a fresh batch was taken for a duplicate"),
            }
        }
        busy += started.elapsed();
    }
    ensure!(
        ingestor.state().sim.total() == folded as f64,
        "counts disagree"
    );
    Ok(folded as f64 / busy.as_secs_f64())
}

/// What the learner soak measured.
struct SoakFigures {
    transitions_per_s: f64,
    window_s: f64,
    policies_published: u64,
    latencies: LatencyHistogram,
    untimestamped: u64,
    rss_idle_mb: f64,
    rss_start_mb: f64,
    rss_end_mb: f64,
    rss_max_mb: f64,
    final_policy_version: u64,
    published: u64,
}

/// The learner summary as printed (the fields the bench checks).
#[derive(Deserialize)]
struct PrintedSummary {
    policy_version: u64,
    sim_transitions: u64,
    duplicates: u64,
    rejected: keyexprs::RejectCounts,
}

/// Phase 2: the learner child fed by the workers.
async fn learner_soak(a: &BenchArgs, env_hash: u64, dir: &Path) -> anyhow::Result<SoakFigures> {
    let keys = FleetKeys::new(FLEET)?;
    let endpoint = free_endpoint()?;
    // The learner's session timestamps its puts (HLC): the policy latency's start.
    let config = dir.join("learner-zenoh.json5");
    std::fs::write(
        &config,
        "{ mode: \"peer\", scouting: { multicast: { enabled: false } }, \
         timestamping: { enabled: true } }",
    )?;
    let zenoh = ZenohArgs {
        fleet: FLEET.to_owned(),
        listen: vec![endpoint.clone()],
        zenoh_config: Some(config),
        ..ZenohArgs::default()
    };
    let soak_s = a.minutes * 60.0;
    let backstop = a.warmup_seconds + soak_s + 2.0 * CHILD_TIMEOUT.as_secs_f64();
    let mut args = vec!["learner".to_owned()];
    args.extend(zenoh.to_cli());
    args.extend(
        [
            "--id",
            LEARNER_ID,
            "--ack-interval-ms",
            &a.ack_interval_ms.to_string(),
            "--stats-interval-ms",
            "250",
            "--duration",
            &backstop.to_string(),
        ]
        .map(str::to_owned),
    );
    let child = ChildProc::spawn(&args)?;
    let probe = Arc::new(Probe::new());
    let workers = open_workers(a.workers, &endpoint, a.batch, env_hash, &probe).await?;
    let monitor = &workers[0].session;
    wait_alive(monitor, &keys.alive(Role::Learner, LEARNER_ID)?).await?;
    let rss_idle_mb = rss_mb(child.pid())?;
    let threads = start_publishing(&workers, Some(a.window), &probe);
    tokio::time::sleep(Duration::from_secs_f64(a.warmup_seconds)).await;
    // Subscribed only now, so that the first stats message is a fresh one.
    let stats = monitor
        .declare_subscriber(keys.stats(Role::Learner, LEARNER_ID)?)
        .await
        .map_err(anyhow::Error::from_boxed)?;
    let first: LearnerStats = next_json(&stats).await?;
    probe.recording.store(true, Ordering::Release);
    let rss_start_mb = rss_mb(child.pid())?;
    let mut rss_max_mb = rss_start_mb;
    let bar = ProgressBar::new((soak_s * 1e3) as u64).with_style(ProgressStyle::with_template(
        "soak {bar:40} {elapsed}/{duration} {msg}",
    )?);
    let started = Instant::now();
    let mut last = first.clone();
    while started.elapsed().as_secs_f64() < soak_s {
        last = next_json(&stats).await?;
        rss_max_mb = rss_max_mb.max(rss_mb(child.pid())?);
        bar.set_position(started.elapsed().as_millis() as u64);
        bar.set_message(format!(
            "{:.1} M transitions/s, policy v{}, RSS {:.1} MiB",
            last.transitions_per_s / 1e6,
            last.policy_version,
            rss_mb(child.pid())?
        ));
    }
    bar.finish_and_clear();
    probe.recording.store(false, Ordering::Release);
    let rss_end_mb = rss_mb(child.pid())?;
    let end = last;
    let published = stop_publishing(&probe, threads)?;

    // Everything published must be folded, once.
    let deadline = Instant::now() + CHILD_TIMEOUT;
    let mut latest = end.clone();
    while latest.sim_transitions < published {
        ensure!(
            Instant::now() < deadline,
            "learner folded {} of {published} transitions",
            latest.sim_transitions
        );
        latest = next_json(&stats).await?;
    }
    drop(stats);
    let out = child.terminate()?;
    close_workers(workers).await?;
    let summary: PrintedSummary = serde_json::from_str(
        out.lines()
            .last()
            .context("the learner printed no summary")?,
    )?;
    ensure!(
        summary.sim_transitions == published
            && summary.duplicates == 0
            && summary.rejected.total() == 0,
        "learner folded {} of {published} transitions, {} duplicates, {:?} rejected",
        summary.sim_transitions,
        summary.duplicates,
        summary.rejected
    );
    let latencies = std::mem::replace(
        &mut *probe.latencies.lock().unwrap_or_else(|e| e.into_inner()),
        LatencyHistogram::new(),
    );
    let window_s = end.uptime_s - first.uptime_s;
    Ok(SoakFigures {
        transitions_per_s: (end.sim_transitions - first.sim_transitions) as f64 / window_s,
        window_s,
        policies_published: end.policy_version - first.policy_version,
        final_policy_version: summary.policy_version,
        latencies,
        untimestamped: probe.untimestamped.load(Ordering::Relaxed),
        rss_idle_mb,
        rss_start_mb,
        rss_end_mb,
        rss_max_mb,
        published,
    })
}

/// What the raw-Zenoh phase measured.
struct RawFigures {
    messages_per_s: f64,
    bytes_per_s: f64,
}

/// Phase 3: the same workers, unthrottled, to a sink that only counts.
async fn raw_zenoh(a: &BenchArgs, env_hash: u64) -> anyhow::Result<RawFigures> {
    let keys = FleetKeys::new(FLEET)?;
    let endpoint = free_endpoint()?;
    let zenoh = ZenohArgs {
        fleet: FLEET.to_owned(),
        listen: vec![endpoint.clone()],
        ..ZenohArgs::default()
    };
    let backstop = a.warmup_seconds + a.raw_seconds + 2.0 * CHILD_TIMEOUT.as_secs_f64();
    let mut args = vec!["raw-sink".to_owned()];
    args.extend(zenoh.to_cli());
    args.extend(["--duration".to_owned(), backstop.to_string()]);
    let child = ChildProc::spawn(&args)?;
    let probe = Arc::new(Probe::new());
    let workers = open_workers(a.workers, &endpoint, a.batch, env_hash, &probe).await?;
    let monitor = &workers[0].session;
    wait_alive(monitor, &keys.alive(Role::Watcher, RAW_SINK_ID)?).await?;
    let threads = start_publishing(&workers, None, &probe);
    tokio::time::sleep(Duration::from_secs_f64(a.warmup_seconds)).await;
    let stats = monitor
        .declare_subscriber(keys.stats(Role::Watcher, RAW_SINK_ID)?)
        .await
        .map_err(anyhow::Error::from_boxed)?;
    let first: RawCounts = next_json(&stats).await?;
    let mut end = first;
    while end.uptime_s - first.uptime_s < a.raw_seconds {
        end = next_json(&stats).await?;
    }
    let published = stop_publishing(&probe, threads)?;
    drop(stats);
    drop(child);
    close_workers(workers).await?;
    ensure!(published > 0, "nothing was published");
    let dt = end.uptime_s - first.uptime_s;
    Ok(RawFigures {
        messages_per_s: (end.messages - first.messages) as f64 / dt,
        bytes_per_s: (end.bytes - first.bytes) as f64 / dt,
    })
}

/// The encoded size of one worker batch.
fn payload_bytes(batch: usize, env_hash: u64) -> anyhow::Result<usize> {
    let pool = grid_batches(0, batch)?;
    Ok(encode(&TransitionBatch {
        schema_version: SCHEMA_VERSION,
        fleet: Cow::Borrowed(FLEET),
        env_hash,
        source: Source::Sim,
        worker_id: Cow::Borrowed("bench-w0"),
        run_id: keyexprs::new_run_id(),
        seq: 1 << 20,
        low_water: 1 << 20,
        policy_version: 1 << 10,
        transitions: pool[0].view(),
    })?
    .len())
}

async fn bench(a: BenchArgs) -> anyhow::Result<()> {
    ensure!(
        a.minutes > 0.0 && a.raw_seconds > 0.0 && a.core_seconds > 0.0,
        "durations must be positive"
    );
    ensure!(
        a.workers >= 1 && a.batch >= 1 && a.window >= 1,
        "--workers, --batch and --window must be at least 1"
    );
    let env_hash = EnvArgs::default().spec()?.fingerprint();
    let dir = TempDir(std::env::temp_dir().join(format!("bench-ingest-{}", std::process::id())));
    std::fs::create_dir_all(&dir.0)?;
    let bytes = payload_bytes(a.batch, env_hash)?;
    eprintln!(
        "[1/3] ingest core: Ingestor::ingest in this process, {:.1} s",
        a.core_seconds
    );
    let core = tokio::task::block_in_place(|| ingest_core(a.batch, env_hash, a.core_seconds))?;
    eprintln!(
        "[2/3] learner soak: {} workers -> learner child (sc_rmax), {:.2} min after {:.1} s warm-up",
        a.workers, a.minutes, a.warmup_seconds
    );
    let soak = learner_soak(&a, env_hash, &dir.0).await?;
    eprintln!(
        "[3/3] raw zenoh: {} workers -> counting sink, {:.1} s",
        a.workers, a.raw_seconds
    );
    let raw = raw_zenoh(&a, env_hash).await?;

    let raw_tps = raw.messages_per_s * a.batch as f64;
    let ratio = soak.transitions_per_s / raw_tps;
    let lat = &soak.latencies;
    let (p50, p99, max) = (lat.quantile(0.5), lat.quantile(0.99), lat.max_ms);
    let meets = soak.transitions_per_s >= BAR_TRANSITIONS_PER_S;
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
            format!("{:.2} M transitions/s", core / 1e6),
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
        "ingest_core_transitions_per_s": core,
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
        "what": "transitions_per_s: sim transitions folded by the real learner node (child process, sc_rmax on the 16x16 grid, EM + planning on the default cadence) per second of its uptime after the warm-up, fed over loopback Zenoh by `workers` peer sessions publishing TransitionBatch payloads of `batch_transitions` with ack-window flow control; raw_zenoh_*: the same payloads unthrottled to a child whose subscriber only counts; latency: Zenoh HLC timestamp of the learner's policy put to decode at each worker, during the soak; rss: learner child VmRSS (MiB) before load (idle), after the warm-up (start), at the end of the soak (end), max over the soak; ingest_core: Ingestor::ingest alone in-process on 1024 fresh payloads per round",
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
