//! The learner's durable state: snapshots ([`Checkpoint`]) plus the ingest log ([`log`]),
//! written so that each round of acknowledgements costs at most the smaller of what arrived
//! since the last round and the whole state.
//!
//! Between two rounds the folded batches are framed into a buffer. At the round
//! ([`StateStore::sync`]) the buffer is appended to the log and fsynced, unless it outgrew
//! the last snapshot, or the log did: then a new snapshot is written instead (it covers
//! everything, and starts the next log generation). The buffer stops growing once it passes
//! the snapshot's size, so it never holds more than one state's worth of bytes. So a small
//! state (the grid) is written whole at each round, and a large one (the snake) is written
//! whole only once its log has grown as large, with just the new batches in between.
//!
//! Logs of the generations before the previous snapshot's are removed after each snapshot;
//! the previous snapshot and the logs from its generation on stay, so that a damaged newest
//! snapshot falls back to the previous one plus those logs.

use super::log::{self, IngestLog};
use super::Checkpoint;
use anyhow::Context;
use std::path::{Path, PathBuf};

/// The learner's checkpoint file, its log and the round's buffer.
#[derive(Debug)]
pub struct StateStore {
    path: PathBuf,
    log: IngestLog,
    /// The generation of the previous snapshot's log (logs before it can go).
    previous_generation: u64,
    /// Bytes of the last snapshot.
    snapshot_bytes: u64,
    /// Framed records since the last sync.
    pending: Vec<u8>,
    /// The buffer outgrew the snapshot, or appending failed: the next sync writes a snapshot.
    snapshot_due: bool,
    /// Bytes written so far: snapshots and log appends.
    written: u64,
}

impl StateStore {
    /// Starts the store at `path` with a snapshot of `state` (the resumed and replayed state,
    /// or a fresh one): its log generation follows every log already on disk, so nothing on
    /// disk is replayed twice. When that leaves no previous generation (a fresh start), the
    /// snapshot is written twice, so that a newest snapshot damaged later always has a
    /// fallback: the previous one plus the logs from its generation on.
    pub fn start(path: &Path, state: Checkpoint) -> anyhow::Result<StateStore> {
        let on_disk = log::generations(path)?;
        let previous_generation = state.log_generation;
        let next = on_disk
            .last()
            .map_or(previous_generation, |&g| g.max(previous_generation))
            + 1;
        let mut store = StateStore {
            path: path.to_owned(),
            log: IngestLog::create(path, next)
                .with_context(|| format!("creating {}", log::log_path(path, next).display()))?,
            previous_generation,
            snapshot_bytes: 0,
            pending: Vec::new(),
            snapshot_due: false,
            written: 0,
        };
        store.write_snapshot(state.clone(), next)?;
        if !super::previous_generation(path).exists() {
            store.write_snapshot(state, next)?;
        }
        Ok(store)
    }

    /// Frames a folded batch for the next sync.
    pub fn log_batch(&mut self, key: &str, payload: &[u8]) {
        if !self.snapshot_due {
            log::frame_batch(&mut self.pending, key, payload);
            self.check_growth();
        }
    }

    /// Frames a newly published policy version for the next sync.
    pub fn log_version(&mut self, v: u64) {
        if !self.snapshot_due {
            log::frame_version(&mut self.pending, v);
            self.check_growth();
        }
    }

    /// Makes the next sync write a snapshot (at shutdown, so the next start replays nothing).
    pub fn request_snapshot(&mut self) {
        self.snapshot_due = true;
        self.pending.clear();
    }

    /// Whether the next sync writes a snapshot (it needs the state).
    pub fn snapshot_due(&self) -> bool {
        self.snapshot_due || self.log.bytes() + self.pending.len() as u64 > self.snapshot_bytes
    }

    /// Makes everything since the last sync durable: appends the buffer to the log, or, when
    /// [`StateStore::snapshot_due`], writes `state()` as a snapshot. `Err`: nothing since
    /// the last successful sync may be acknowledged; the next sync writes a snapshot.
    pub fn sync(&mut self, state: impl FnOnce() -> Checkpoint) -> anyhow::Result<()> {
        if self.snapshot_due() {
            let next = self.log.generation() + 1;
            self.write_snapshot(state(), next)?;
            return Ok(());
        }
        if self.pending.is_empty() {
            return Ok(());
        }
        match self.log.append_synced(&self.pending) {
            Ok(()) => {
                self.written += self.pending.len() as u64;
                self.pending.clear();
                Ok(())
            }
            Err(e) => {
                self.snapshot_due = true;
                self.pending.clear();
                Err(e).with_context(|| {
                    format!(
                        "appending to {}",
                        log::log_path(&self.path, self.log.generation()).display()
                    )
                })
            }
        }
    }

    /// Bytes written so far (snapshots and log appends).
    pub fn bytes_written(&self) -> u64 {
        self.written
    }

    fn check_growth(&mut self) {
        if self.pending.len() as u64 > self.snapshot_bytes {
            self.pending = Vec::new();
            self.snapshot_due = true;
        }
    }

    /// Writes `state` as the snapshot followed by log `generation`, opens that log, and
    /// removes the logs the previous snapshot no longer needs.
    fn write_snapshot(&mut self, mut state: Checkpoint, generation: u64) -> anyhow::Result<()> {
        state.log_generation = generation;
        let bytes = state
            .save(&self.path)
            .with_context(|| format!("writing {}", self.path.display()))?;
        if generation != self.log.generation() {
            self.log = IngestLog::create(&self.path, generation)?;
        }
        let previous = std::mem::replace(&mut self.previous_generation, generation);
        log::remove_before(&self.path, previous)?;
        self.snapshot_bytes = bytes;
        self.written += bytes;
        self.pending.clear();
        self.snapshot_due = false;
        Ok(())
    }
}
