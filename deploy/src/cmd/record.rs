//! `snakectl record`: writes every transition batch, policy and stats message of a fleet to an
//! MCAP recording ([`crate::recording`]), the wire payloads byte for byte as they arrive.
//!
//! Zenoh's callbacks only move each sample into an unbounded channel; a writer thread appends
//! the messages, closes a chunk at least every 200 ms (a chunk is written whole, so a crash of
//! the recorder loses at most the open chunk) and fsyncs every second and at the end, where it
//! also writes the summary and footer. The environment options (`--env`, `--layout-seed`,
//! `--sim-config`) say what the fleet runs; they go into the recording's metadata with their
//! env hash, so `replay` and `render --recording` need no environment options, and every
//! recorded batch or policy of another env hash is counted (`env_mismatch`) and logged.
//! The recorder declares the liveliness token `alive/watcher/<id>` once its subscribers are
//! up, so a script can wait for it before starting the fleet.

use crate::recording::{ChannelKind, RecordingMeta, RecordingWriter};
use agents::envs::EnvArgs;
use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};
use keyexprs::runtime::{LogBudget, ZenohArgs};
use keyexprs::{decode, to_json, FleetKeys, Policy, Role, TransitionBatch};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, RecvTimeoutError};
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// A chunk is closed at least this often while messages arrive.
pub const CHUNK_INTERVAL: Duration = Duration::from_millis(200);
/// The recording is fsynced at least this often.
pub const SYNC_INTERVAL: Duration = Duration::from_secs(1);
/// A chunk is closed early once its payloads reach this many bytes (the writer's memory).
pub const MAX_CHUNK_BYTES: u64 = 4 << 20;

/// Options of `snakectl record`.
#[derive(Debug, Clone, clap::Args)]
pub struct RecordArgs {
    /// Zenoh connection; `--fleet` is the fleet recorded.
    #[command(flatten)]
    pub zenoh: ZenohArgs,
    /// The environment the fleet runs (stored in the recording with its env hash).
    #[command(flatten)]
    pub env: EnvArgs,
    /// The recording to write (`.mcap`).
    pub out: PathBuf,
    /// Node id of the recorder (`alive/watcher/<id>`).
    #[arg(long, default_value = "recorder")]
    pub id: String,
    /// Stop after this many seconds [default: until SIGINT/SIGTERM].
    #[arg(long)]
    pub duration: Option<f64>,
    /// Overwrite an existing file.
    #[arg(long)]
    pub force: bool,
    /// Print a JSON line (`"event":"chunk"`) just before each chunk is closed: what the file
    /// holds once that chunk is complete (for checking what a crashed recording kept).
    #[arg(long)]
    pub report_chunks: bool,
}

/// What the recorder prints when it stops (and, with `--report-chunks`, before each chunk).
#[derive(Debug, Clone, Default, Serialize)]
pub struct RecordSummary {
    /// `"summary"` (or `"chunk"`).
    pub event: &'static str,
    /// Messages written, every channel.
    pub messages: u64,
    /// Messages written per channel topic.
    pub per_channel: BTreeMap<String, u64>,
    /// Chunks closed.
    pub chunks: u64,
    /// Transition batches written.
    pub batches: u64,
    /// Policies written (each on its postcard and its JSON channel).
    pub policies: u64,
    /// Stats messages written.
    pub stats: u64,
    /// Batches and policies of another env hash than the recording's (written all the same).
    pub env_mismatch: u64,
    /// Payloads that do not decode (written all the same; a policy gets no JSON copy).
    pub undecodable: u64,
    /// Bytes of the recording.
    pub bytes: u64,
}

/// Which subscriber a sample came from.
#[derive(Debug, Clone, Copy)]
enum Sub {
    Transitions,
    Policy,
    Stats,
}

/// One received sample.
struct Entry {
    sub: Sub,
    key: String,
    log_time_ns: u64,
    payload: Vec<u8>,
}

fn now_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// Records until SIGINT/SIGTERM or `--duration`.
pub(super) async fn run(args: &RecordArgs) -> anyhow::Result<RecordSummary> {
    let keys = FleetKeys::new(&args.zenoh.fleet)?;
    keyexprs::check_segment("node id", &args.id)?;
    let meta = RecordingMeta::new(&args.zenoh.fleet, &args.env, now_ns() / 1_000_000)?;
    let writer = RecordingWriter::create(&args.out, &meta, args.force)?;
    let session = args.zenoh.open().await.map_err(anyhow::Error::from_boxed)?;
    let (tx, rx) = mpsc::channel::<Entry>();
    let mut subscribers = Vec::new();
    for (sub, key) in [
        (Sub::Transitions, keys.all_transitions()),
        (Sub::Policy, keys.policy()),
        (Sub::Stats, keys.all_stats()),
    ] {
        let tx = tx.clone();
        subscribers.push(
            session
                .declare_subscriber(key)
                .callback(move |s| {
                    let _ = tx.send(Entry {
                        sub,
                        key: s.key_expr().as_str().to_owned(),
                        log_time_ns: now_ns(),
                        payload: s.payload().to_bytes().into_owned(),
                    });
                })
                .await
                .map_err(anyhow::Error::from_boxed)?,
        );
    }
    drop(tx);
    let token = session
        .liveliness()
        .declare_token(keys.alive(Role::Watcher, &args.id)?)
        .await
        .map_err(anyhow::Error::from_boxed)?;
    tracing::info!(file = %args.out.display(), fleet = keys.fleet(), "recording");
    let stop = Arc::new(AtomicBool::new(false));
    let writing = {
        let stop = stop.clone();
        let mut w = Writing {
            w: writer,
            env_hash: meta.env_hash,
            report_chunks: args.report_chunks,
            s: RecordSummary {
                event: "summary",
                ..RecordSummary::default()
            },
            log: LogBudget::new(20),
        };
        tokio::task::spawn_blocking(move || {
            w.run(rx, &stop)?;
            w.finish()
        })
    };
    keyexprs::runtime::wait_for_stop(args.duration).await;
    token.undeclare().await.map_err(anyhow::Error::from_boxed)?;
    for s in subscribers {
        s.undeclare().await.map_err(anyhow::Error::from_boxed)?;
    }
    stop.store(true, Ordering::Release);
    let summary = writing.await.context("writer thread panicked")??;
    session.close().await.map_err(anyhow::Error::from_boxed)?;
    Ok(summary)
}

/// The writer thread's state.
struct Writing {
    w: RecordingWriter,
    env_hash: u64,
    report_chunks: bool,
    s: RecordSummary,
    log: LogBudget,
}

impl Writing {
    /// Appends every entry; closes a chunk every [`CHUNK_INTERVAL`], fsyncs every
    /// [`SYNC_INTERVAL`]; drains at stop.
    fn run(&mut self, rx: mpsc::Receiver<Entry>, stop: &AtomicBool) -> anyhow::Result<()> {
        let bar = ProgressBar::new_spinner();
        bar.set_style(ProgressStyle::with_template("{spinner} {msg}")?);
        let (mut chunked, mut synced) = (Instant::now(), Instant::now());
        loop {
            match rx.recv_timeout(Duration::from_millis(50)) {
                Ok(e) => self.append(e)?,
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => break,
            }
            if stop.load(Ordering::Acquire) {
                while let Ok(e) = rx.try_recv() {
                    self.append(e)?;
                }
                break;
            }
            if chunked.elapsed() >= CHUNK_INTERVAL || self.w.open_chunk_bytes() >= MAX_CHUNK_BYTES {
                chunked = Instant::now();
                self.close_chunk()?;
                bar.set_message(format!(
                    "{} messages, {} chunks, {:.1} MB",
                    self.w.messages,
                    self.w.chunks,
                    self.w.bytes() as f64 / 1e6
                ));
                bar.tick();
            }
            if synced.elapsed() >= SYNC_INTERVAL {
                synced = Instant::now();
                self.close_chunk()?;
                self.w.sync()?;
            }
        }
        bar.finish_and_clear();
        Ok(())
    }

    /// Closes the open chunk, if any, saying first what the file holds with it.
    fn close_chunk(&mut self) -> anyhow::Result<()> {
        if self.w.open_chunk_messages() == 0 {
            return Ok(());
        }
        if self.report_chunks {
            let line = RecordSummary {
                event: "chunk",
                messages: self.w.messages,
                per_channel: self.w.per_channel.clone(),
                chunks: self.w.chunks + 1,
                ..self.s.clone()
            };
            println!("{}", serde_json::to_string(&line)?);
        }
        Ok(self.w.flush()?)
    }

    /// Writes one sample on its channels; counts and logs what does not decode or is of
    /// another environment.
    fn append(&mut self, e: Entry) -> anyhow::Result<()> {
        let (t, key) = (e.log_time_ns, e.key.as_str());
        let env_hash = match e.sub {
            Sub::Transitions => {
                self.w.write(ChannelKind::Transitions, key, t, &e.payload)?;
                self.s.batches += 1;
                decode::<TransitionBatch>(&e.payload).map(|b| b.env_hash)
            }
            Sub::Policy => {
                self.w.write(ChannelKind::Policy, key, t, &e.payload)?;
                self.s.policies += 1;
                match decode::<Policy>(&e.payload) {
                    Ok(p) => {
                        let json = to_json(&p)?;
                        self.w.write(ChannelKind::PolicyJson, key, t, &json)?;
                        Ok(p.env_hash)
                    }
                    Err(err) => Err(err),
                }
            }
            Sub::Stats => {
                self.w.write(ChannelKind::Stats, key, t, &e.payload)?;
                self.s.stats += 1;
                if serde_json::from_slice::<serde::de::IgnoredAny>(&e.payload).is_err() {
                    self.s.undecodable += 1;
                    if self.log.allow("undecodable payloads") {
                        tracing::warn!("stats on {key} are not JSON (recorded as received)");
                    }
                }
                return Ok(());
            }
        };
        match env_hash {
            Ok(h) if h == self.env_hash => {}
            Ok(h) => {
                self.s.env_mismatch += 1;
                if self.log.allow("env-hash mismatches") {
                    tracing::warn!(
                        "{key}: env hash {h:#018x}, the recording's is {:#018x} (recorded as \
                         received; replay will reject it; are --env/--sim-config the fleet's?)",
                        self.env_hash
                    );
                }
            }
            Err(err) => {
                self.s.undecodable += 1;
                if self.log.allow("undecodable payloads") {
                    tracing::warn!("{key}: {err} (recorded as received)");
                }
            }
        }
        Ok(())
    }

    /// Writes the summary and footer; the summary line.
    fn finish(mut self) -> anyhow::Result<RecordSummary> {
        self.close_chunk()?;
        self.s.messages = self.w.messages;
        self.s.per_channel = self.w.per_channel.clone();
        self.s.chunks = self.w.chunks;
        self.s.bytes = self.w.finish()?;
        Ok(self.s)
    }
}
