//! `snakectl record`: writes every transition batch and every policy of a fleet to a
//! [`crate::snakelog`] file, byte for byte as they arrive.
//!
//! Zenoh's callbacks only move each sample into an unbounded channel; a writer thread
//! appends the frames, hands them to the OS every 200 ms (a crash of the recorder then loses
//! at most that much) and fsyncs every second and at the end. The recorder declares the
//! liveliness token `alive/watcher/<id>` once its subscribers are up, so a script can wait
//! for it before starting the fleet.

use crate::snakelog::{Entry, EntryKind, LogHeader, LogWriter};
use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};
use keyexprs::runtime::ZenohArgs;
use keyexprs::{FleetKeys, Role};
use serde::Serialize;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, RecvTimeoutError};
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// Options of `snakectl record`.
#[derive(Debug, Clone, clap::Args)]
pub struct RecordArgs {
    /// Zenoh connection; `--fleet` is the fleet recorded.
    #[command(flatten)]
    pub zenoh: ZenohArgs,
    /// The log file to write (`.snakelog`).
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
}

/// What the recorder prints when it stops.
#[derive(Debug, Clone, Default, Serialize)]
pub struct RecordSummary {
    /// Always `"summary"`.
    pub event: &'static str,
    /// Transition batches written.
    pub batches: u64,
    /// Policies written.
    pub policies: u64,
    /// Bytes of the log.
    pub bytes: u64,
}

/// Records until SIGINT/SIGTERM or `--duration`.
pub(super) async fn run(args: &RecordArgs) -> anyhow::Result<RecordSummary> {
    let keys = FleetKeys::new(&args.zenoh.fleet)?;
    keyexprs::check_segment("node id", &args.id)?;
    let header = LogHeader {
        fleet: args.zenoh.fleet.clone(),
        started_unix_ms: SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map_or(0, |d| d.as_millis() as u64),
        writer: format!("snakectl {}", env!("CARGO_PKG_VERSION")),
    };
    let writer = LogWriter::create(&args.out, &header, args.force)?;
    let session = args.zenoh.open().await.map_err(anyhow::Error::from_boxed)?;
    let started = Instant::now();
    let (tx, rx) = mpsc::channel::<Entry>();
    let mut subscribers = Vec::new();
    for (kind, key) in [
        (EntryKind::Transitions, keys.all_transitions()),
        (EntryKind::Policy, keys.policy()),
    ] {
        let tx = tx.clone();
        subscribers.push(
            session
                .declare_subscriber(key)
                .callback(move |s| {
                    let _ = tx.send(Entry {
                        t_ms: started.elapsed().as_millis() as u64,
                        kind,
                        key: s.key_expr().as_str().to_owned(),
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
        tokio::task::spawn_blocking(move || write_loop(writer, rx, &stop))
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

/// Appends every entry; flushes every 200 ms, fsyncs every second; drains and syncs at stop.
fn write_loop(
    mut w: LogWriter,
    rx: mpsc::Receiver<Entry>,
    stop: &AtomicBool,
) -> anyhow::Result<RecordSummary> {
    let bar = ProgressBar::new_spinner();
    bar.set_style(ProgressStyle::with_template("{spinner} {msg}")?);
    let mut s = RecordSummary {
        event: "summary",
        ..RecordSummary::default()
    };
    let (mut flushed, mut synced) = (Instant::now(), Instant::now());
    let mut append = |w: &mut LogWriter, e: Entry| -> anyhow::Result<()> {
        w.append(&e)?;
        match e.kind {
            EntryKind::Transitions => s.batches += 1,
            EntryKind::Policy => s.policies += 1,
        }
        Ok(())
    };
    loop {
        match rx.recv_timeout(Duration::from_millis(50)) {
            Ok(e) => append(&mut w, e)?,
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => break,
        }
        if stop.load(Ordering::Acquire) {
            while let Ok(e) = rx.try_recv() {
                append(&mut w, e)?;
            }
            break;
        }
        if flushed.elapsed() >= Duration::from_millis(200) {
            flushed = Instant::now();
            w.flush()?;
            bar.set_message(format!(
                "{} entries, {:.1} MB",
                w.entries,
                w.bytes as f64 / 1e6
            ));
            bar.tick();
        }
        if synced.elapsed() >= Duration::from_secs(1) {
            synced = Instant::now();
            w.sync()?;
        }
    }
    w.sync()?;
    bar.finish_and_clear();
    s.bytes = w.bytes;
    Ok(s)
}
