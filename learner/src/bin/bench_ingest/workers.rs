//! The publishing workers both Zenoh phases share: each a Zenoh session that publishes
//! pre-built grid batches (under ack-window flow control when given) and times the policy
//! it hears back; and the helpers to watch a child (liveliness, JSON stats).

use crate::latency::LatencyHistogram;
use crate::{CHILD_TIMEOUT, FLEET, POOL_BATCHES};
use agents::envs::{EnvArgs, Environment, GridWorld};
use anyhow::{ensure, Context};
use keyexprs::runtime::ZenohArgs;
use keyexprs::{
    decode, encode, from_json, Ack, BatchStamp, FleetKeys, PackedTransitions, Policy, Source,
    TransitionBatch, WireMessage,
};
use serde::Deserialize;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant, SystemTime};
use zenoh::handlers::FifoChannelHandler;
use zenoh::pubsub::Subscriber;
use zenoh::qos::CongestionControl;
use zenoh::sample::Sample;
use zenoh::{Session, Wait};

/// A subscriber to a child's stats.
pub type StatsSubscriber = Subscriber<FifoChannelHandler<Sample>>;

/// What every worker of a phase shares with the bench.
pub struct Probe {
    /// Policy propagation latencies seen while `recording`.
    pub latencies: Mutex<LatencyHistogram>,
    /// Policies without a Zenoh timestamp (timestamping off on the publisher).
    pub untimestamped: AtomicU64,
    pub recording: AtomicBool,
    pub stop: AtomicBool,
}

impl Probe {
    pub fn new() -> Self {
        Probe {
            latencies: Mutex::new(LatencyHistogram::new()),
            untimestamped: AtomicU64::new(0),
            recording: AtomicBool::new(false),
            stop: AtomicBool::new(false),
        }
    }
}

/// One publishing worker: its session, its batches, and what it hears back.
pub struct Worker {
    id: String,
    pub session: Session,
    run_id: u64,
    pool: Vec<PackedTransitions<'static>>,
    env_hash: u64,
    /// First sequence number not yet acknowledged by the learner.
    acked_next: Arc<AtomicU64>,
    /// The newest policy version received.
    policy_version: Arc<AtomicU64>,
    _subscribers: Vec<Subscriber<()>>,
}

impl Worker {
    /// Opens worker `index`'s session to `endpoint`, publishing batches of `pool` in turn,
    /// and subscribes to its acks and the policy.
    pub async fn open(
        index: usize,
        endpoint: &str,
        pool: Vec<PackedTransitions<'static>>,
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
            pool,
            id,
            session,
            run_id,
            env_hash,
            acked_next,
            policy_version,
            _subscribers: vec![acks, policies],
        })
    }

    /// Batches the learner has acknowledged, contiguously from the first.
    pub fn acked_batches(&self) -> u64 {
        self.acked_next.load(Ordering::Acquire)
    }

    /// Publishes batches until `probe.stop`, keeping at most `window` unacknowledged ones in
    /// flight when given, and at most `pace` transitions a second when given. Returns the
    /// transitions published.
    pub fn publish(
        &self,
        window: Option<u64>,
        pace: Option<f64>,
        probe: &Probe,
    ) -> anyhow::Result<u64> {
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
        let stamp = BatchStamp {
            fleet: FLEET.into(),
            env_hash: self.env_hash,
            source: Source::Sim,
            worker_id: self.id.clone(),
            run_id: self.run_id,
        };
        let (mut seq, mut sent) = (0u64, 0u64);
        let started = Instant::now();
        while !probe.stop.load(Ordering::Acquire) {
            let acked = self.acked_next.load(Ordering::Acquire);
            let early = pace.is_some_and(|p| sent as f64 > p * started.elapsed().as_secs_f64());
            if early || window.is_some_and(|w| seq >= acked + w) {
                std::thread::sleep(Duration::from_micros(200));
                continue;
            }
            let transitions = &self.pool[seq as usize % self.pool.len()];
            let payload = encode(&stamp.batch(
                seq,
                acked,
                self.policy_version.load(Ordering::Acquire),
                transitions.view(),
            ))?;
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
pub fn grid_batches(seed: u64, n: usize) -> anyhow::Result<Vec<PackedTransitions<'static>>> {
    let env_args = EnvArgs::default();
    let n_actions = env_args.spec()?.ram.spec().n_actions;
    let mut env = GridWorld::new(env_args.grid_config())?.with_noise_seed(seed);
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
pub async fn open_workers(
    n: usize,
    endpoint: &str,
    batch: usize,
    env_hash: u64,
    probe: &Arc<Probe>,
) -> anyhow::Result<Vec<Arc<Worker>>> {
    let mut out = Vec::with_capacity(n);
    for i in 0..n {
        let pool = grid_batches(i as u64, batch)?;
        out.push(Arc::new(
            Worker::open(i, endpoint, pool, env_hash, probe).await?,
        ));
    }
    Ok(out)
}

/// Runs [`Worker::publish`] of every worker on its own thread.
pub fn start_publishing(
    workers: &[Arc<Worker>],
    window: Option<u64>,
    probe: &Arc<Probe>,
) -> Vec<std::thread::JoinHandle<anyhow::Result<u64>>> {
    workers
        .iter()
        .map(|w| {
            let (w, probe) = (w.clone(), probe.clone());
            std::thread::spawn(move || w.publish(window, None, &probe))
        })
        .collect()
}

/// Stops the publishers and sums what they sent.
pub fn stop_publishing(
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
pub async fn close_workers(workers: Vec<Arc<Worker>>) -> anyhow::Result<()> {
    for w in workers {
        let w = Arc::into_inner(w).context("worker still shared")?;
        w.session.close().await.map_err(anyhow::Error::from_boxed)?;
    }
    Ok(())
}

/// Waits (bounded) until the liveliness token `key` is visible from `session`.
pub async fn wait_alive(session: &Session, key: &str) -> anyhow::Result<()> {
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

/// Lets the load run for `warmup_seconds`, then subscribes to `key`: only now, so that the
/// first message is a fresh one.
pub async fn watch_after_warmup(
    session: &Session,
    warmup_seconds: f64,
    key: String,
) -> anyhow::Result<StatsSubscriber> {
    tokio::time::sleep(Duration::from_secs_f64(warmup_seconds)).await;
    session
        .declare_subscriber(key)
        .await
        .map_err(anyhow::Error::from_boxed)
}

/// Receives the next message on `sub` that decodes as JSON `T` (bounded).
pub async fn next_json<T: for<'a> Deserialize<'a>>(sub: &StatsSubscriber) -> anyhow::Result<T> {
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

/// The encoded size of one worker batch.
pub fn payload_bytes(batch: usize, env_hash: u64) -> anyhow::Result<usize> {
    let pool = grid_batches(0, batch)?;
    Ok(encode(
        &BatchStamp {
            fleet: FLEET.into(),
            env_hash,
            source: Source::Sim,
            worker_id: "bench-w0".into(),
            run_id: keyexprs::new_run_id(),
        }
        .batch(1 << 20, 1 << 20, 1 << 10, pool[0].view()),
    )?
    .len())
}
