//! `snakectl replay`: feeds an MCAP recording of `snakectl record` into a learner, for
//! offline pretraining from recorded sim or robot data.
//!
//! The environment comes from the recording's metadata (its env hash is checked against what
//! this build computes), so no environment options are needed. A recording whose recorder was
//! killed is read up to its last complete chunk (`torn` in the summary).
//!
//! - **Directly** (the default): the recorded batches go through the learner's own
//!   [`Ingestor`] (decode, validate, de-duplicate, fold) in recorded order, and with
//!   `--checkpoint` the result is written as a learner checkpoint that `learner --checkpoint`
//!   resumes from. Since the recorder saw the same bytes as the live learner, the counts are
//!   those of the recorded run exactly.
//! - **`--publish`**: the batches are published on the keys they were recorded on, to a
//!   running learner of the recorded fleet; replay waits (bounded) for the learner's
//!   acknowledgements of every recorded run.

use crate::recording::{ChannelKind, RecordingReader};
use anyhow::Context;
use keyexprs::runtime::ZenohArgs;
use keyexprs::{decode, Ack, FleetKeys, Policy, RejectCounts, Role, TransitionBatch, WireMessage};
use learner::checkpoint::Checkpoint;
use learner::{IngestConfig, Ingestor};
use serde::Serialize;
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use zenoh::qos::CongestionControl;

/// Options of `snakectl replay`.
#[derive(Debug, Clone, clap::Args)]
pub struct ReplayArgs {
    /// The recording (`.mcap`, written by `snakectl record`).
    pub log: PathBuf,
    /// Write the replayed counts as a learner checkpoint (resume a learner from it).
    #[arg(long, value_name = "FILE", conflicts_with = "publish")]
    pub checkpoint: Option<PathBuf>,
    /// Overwrite an existing checkpoint.
    #[arg(long)]
    pub force: bool,
    /// Publish the batches to a running learner instead (Zenoh options below; the keys are
    /// the recorded ones, so the learner must run the recorded fleet).
    #[arg(long)]
    pub publish: bool,
    /// Zenoh connection for `--publish`.
    #[command(flatten)]
    pub zenoh: ZenohArgs,
    /// With `--publish`: how long to wait for a learner and for its acknowledgements (ms).
    #[arg(long, default_value_t = 20_000)]
    pub wait_ms: u64,
}

/// What replay prints at the end.
#[derive(Debug, Clone, Default, Serialize)]
pub struct ReplaySummary {
    /// Always `"summary"`.
    pub event: &'static str,
    /// The recorded fleet.
    pub fleet: String,
    /// Transition batches in the recording.
    pub recorded_batches: u64,
    /// Policies in the recording.
    pub recorded_policies: u64,
    /// The last recorded policy version.
    pub last_policy_version: u64,
    /// Messages read, every channel.
    pub messages: u64,
    /// Messages read per channel topic.
    pub per_channel: BTreeMap<String, u64>,
    /// Complete chunks read.
    pub chunks: u64,
    /// The recording ended without its footer (its recorder was killed): read up to its last
    /// complete chunk.
    pub torn: bool,
    /// Direct mode: sim transitions folded.
    pub sim_transitions: u64,
    /// Direct mode: real transitions folded.
    pub real_transitions: u64,
    /// Direct mode: sum of the sim count table.
    pub sim_count_total: f64,
    /// Direct mode: sum of the real count table.
    pub real_count_total: f64,
    /// Direct mode: batches folded.
    pub batches: u64,
    /// Direct mode: duplicates dropped.
    pub duplicates: u64,
    /// Direct mode: rejections by kind.
    pub rejected: RejectCounts,
    /// Direct mode: transitions folded per worker; publish mode: acknowledged per worker.
    pub per_worker: BTreeMap<String, u64>,
    /// Publish mode: batches published.
    pub published: u64,
}

/// Replays `args.log` directly or by publishing.
pub(super) async fn run(args: &ReplayArgs) -> anyhow::Result<ReplaySummary> {
    if args.publish {
        publish(args).await
    } else {
        direct(args)
    }
}

/// Folds the log into a fresh [`Ingestor`]; writes a checkpoint if asked.
fn direct(args: &ReplayArgs) -> anyhow::Result<ReplaySummary> {
    let mut rec = RecordingReader::open(&args.log)?;
    let spec = rec.meta.spec(&args.log)?;
    let env_hash = spec.fingerprint();
    let mut ing = Ingestor::new(IngestConfig {
        fleet: rec.meta.fleet.clone(),
        env_hash,
        spec: *spec.ram.spec(),
    });
    let mut s = ReplaySummary {
        event: "summary",
        fleet: rec.meta.fleet.clone(),
        ..ReplaySummary::default()
    };
    while let Some(m) = rec.next_message()? {
        match m.kind {
            ChannelKind::Transitions => {
                s.recorded_batches += 1;
                if let Err(r) = ing.ingest(&m.topic, &m.data) {
                    tracing::warn!("recorded batch on {:?} rejected: {r}", m.topic);
                }
            }
            ChannelKind::Policy => {
                s.recorded_policies += 1;
                match decode::<Policy>(&m.data) {
                    Ok(p) => {
                        s.last_policy_version = s.last_policy_version.max(p.version);
                        ing.set_published_version(s.last_policy_version);
                    }
                    Err(err) => tracing::warn!("recorded policy undecodable: {err}"),
                }
            }
            ChannelKind::PolicyJson | ChannelKind::Stats => {}
        }
    }
    read_to_end(&mut s, rec, &args.log);
    let st = ing.state();
    s.sim_transitions = st.sim_transitions;
    s.real_transitions = st.real_transitions;
    s.sim_count_total = st.sim.total();
    s.real_count_total = st.real.total();
    s.batches = st.batches;
    s.duplicates = st.duplicates;
    s.rejected = st.rejected;
    s.per_worker = ing.worker_transitions().into_iter().collect();
    if let Some(path) = &args.checkpoint {
        write_checkpoint(path, args.force, &s, env_hash, &ing)?;
    }
    Ok(s)
}

fn write_checkpoint(
    path: &Path,
    force: bool,
    s: &ReplaySummary,
    env_hash: u64,
    ing: &Ingestor,
) -> anyhow::Result<()> {
    anyhow::ensure!(
        force || !path.exists(),
        "{} exists: a learner would lose its state (use --force to overwrite)",
        path.display()
    );
    // Past every ingest log already beside it, so that none is replayed onto these counts.
    let log_generation = learner::checkpoint::log::generations(path)?
        .last()
        .map_or(0, |g| g + 1);
    Checkpoint {
        fleet: s.fleet.clone(),
        env_hash,
        agent_config: None,
        epoch: keyexprs::new_epoch(),
        log_generation,
        version: s.last_policy_version,
        ingest: ing.state().clone(),
        agent: None,
    }
    .save(path)
    .with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

/// What one recorded run needs acknowledged.
#[derive(Default)]
struct RunGoal {
    max_seq: u64,
    seqs: HashMap<u64, u64>,
}

/// Files what the reader saw in the summary; warns about a torn tail.
fn read_to_end(s: &mut ReplaySummary, rec: RecordingReader, path: &Path) {
    s.messages = rec.messages;
    s.chunks = rec.chunks;
    s.torn = rec.torn;
    if rec.torn {
        tracing::warn!(
            "{}: no footer (the recorder was killed): read {} messages in {} complete chunks, \
             anything after them skipped",
            path.display(),
            rec.messages,
            rec.chunks
        );
    }
    s.per_channel = rec.per_channel;
}

/// Publishes every recorded batch on its key, then waits for the acknowledgements.
async fn publish(args: &ReplayArgs) -> anyhow::Result<ReplaySummary> {
    let mut rec = RecordingReader::open(&args.log)?;
    rec.meta.spec(&args.log)?;
    let keys = FleetKeys::new(&rec.meta.fleet)?;
    let wait = Duration::from_millis(args.wait_ms);
    let session = args.zenoh.open().await.map_err(anyhow::Error::from_boxed)?;
    let acks = session
        .declare_subscriber(keys.all_acks())
        .await
        .map_err(anyhow::Error::from_boxed)?;
    wait_for_learner(&session, &keys, wait).await?;
    let mut s = ReplaySummary {
        event: "summary",
        fleet: rec.meta.fleet.clone(),
        ..ReplaySummary::default()
    };
    let mut goals: HashMap<(String, u64), RunGoal> = HashMap::new();
    while let Some(m) = rec.next_message()? {
        match m.kind {
            ChannelKind::Policy => s.recorded_policies += 1,
            ChannelKind::PolicyJson | ChannelKind::Stats => {}
            ChannelKind::Transitions => {
                s.recorded_batches += 1;
                if let Ok(b) = decode::<TransitionBatch>(&m.data) {
                    let g = goals
                        .entry((b.worker_id.to_string(), b.run_id))
                        .or_default();
                    g.max_seq = g.max_seq.max(b.seq);
                    g.seqs.insert(b.seq, b.transitions.len() as u64);
                }
                session
                    .put(&m.topic, m.data)
                    .encoding(TransitionBatch::ENCODING)
                    .congestion_control(CongestionControl::Block)
                    .await
                    .map_err(anyhow::Error::from_boxed)?;
                s.published += 1;
            }
        }
    }
    read_to_end(&mut s, rec, &args.log);
    let mut acked: HashMap<(String, u64), u64> = HashMap::new();
    let deadline = Instant::now() + wait;
    let done = |acked: &HashMap<(String, u64), u64>| {
        goals.iter().all(|(k, g)| {
            let want: u64 = g.seqs.values().sum();
            acked.get(k).is_some_and(|&t| t >= want)
        })
    };
    while !done(&acked) {
        let left = deadline.saturating_duration_since(Instant::now());
        anyhow::ensure!(
            !left.is_zero(),
            "the learner did not acknowledge every replayed run within {wait:?}"
        );
        let Ok(Ok(sample)) = tokio::time::timeout(left, acks.recv_async()).await else {
            continue;
        };
        if let Ok(ack) = decode::<Ack>(&sample.payload().to_bytes()) {
            for r in ack.runs {
                let key = (ack.worker_id.clone(), r.run_id);
                if goals.contains_key(&key) {
                    acked.insert(key, r.transitions);
                }
            }
        }
    }
    for ((worker, _), t) in acked {
        *s.per_worker.entry(worker).or_default() += t;
    }
    session.close().await.map_err(anyhow::Error::from_boxed)?;
    Ok(s)
}

/// Waits until a learner's liveliness token is visible (its subscriber is then up).
async fn wait_for_learner(
    session: &zenoh::Session,
    keys: &FleetKeys,
    wait: Duration,
) -> anyhow::Result<()> {
    let deadline = Instant::now() + wait;
    loop {
        let replies = session
            .liveliness()
            .get(keys.alive_role(Role::Learner))
            .timeout(Duration::from_millis(500))
            .await
            .map_err(anyhow::Error::from_boxed)?;
        while let Ok(r) = replies.recv_async().await {
            if r.result().is_ok() {
                return Ok(());
            }
        }
        anyhow::ensure!(
            Instant::now() < deadline,
            "no learner of fleet {} appeared within {wait:?}",
            keys.fleet()
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}
