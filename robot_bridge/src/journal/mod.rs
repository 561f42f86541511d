//! The on-disk, append-only journal of real transition batches: every batch stays on disk
//! until the learner's acknowledgement covers it.
//!
//! **Layout.** A directory of segment files `<id:016x>.seg`, oldest first. A segment starts
//! with the 8-byte header `SNKJ` + format version (u32 LE) and holds records
//! `len: u32 LE | crc32(payload): u32 LE | payload`, the payload being the encoded
//! [`TransitionBatch`] exactly as sent (it names its run id and sequence number). Each
//! record is written with one `write` and `fdatasync`ed before the batch is published.
//!
//! **Crash safety.** On open every segment is scanned. A record cut short by the end of the
//! file (a write a crash interrupted, never published) is a torn tail: the file is
//! truncated there and the cut bytes are counted (`torn_bytes`).
//!
//! **Recovery never destroys data.** A segment of an unknown format version or with a bad
//! header is moved, unread, to `quarantine/` (`quarantined_segments`). A record whose CRC
//! does not match, or whose payload does not decode, is skipped by its length and the rest
//! of the segment is still read; a length that cannot be right (0, or above 16 MiB) makes
//! the rest unreadable. Either way the segment as found is first copied to `quarantine/`,
//! and what is lost is logged and counted (`corrupt_records`, `corrupt_bytes`).
//! A record of an earlier wire schema (a journal kept across an upgrade) is not corrupt: it
//! is upgraded in memory ([`keyexprs::upgrade_batch`]) and resent in the current schema,
//! counted in `upgraded_batches`.
//! A torn tail is thus skipped, never misread, and later appends start in a new segment.
//!
//! **Bound.** The segments' total size never exceeds `max_bytes`: an append that would
//! cross it is refused with [`JournalError::Full`] (the caller keeps the batch and stops the
//! robot from taking new samples, counted in `full_stops`); nothing is ever dropped. A
//! segment is deleted once it is closed and every record in it is acknowledged.
//!
//! **Exactly once.** Recovered batches are resent with their original `(run id, seq)`, so
//! the learner's per-run de-duplication counts each once however often it is resent.

use crate::durable::sync_dir;
use keyexprs::Ack;
use std::collections::{BTreeMap, BTreeSet, VecDeque};
use std::fs::{self, File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use trust::{AckVerdict, LearnerTrust, DEFAULT_TRUSTED_LEARNER};
use watermark::Watermark;

/// The segment header: magic and format.
const MAGIC: &[u8; 4] = b"SNKJ";
/// The journal format version.
pub const JOURNAL_FORMAT: u32 = 1;
/// Bytes of a segment header.
const SEGMENT_HEADER: u64 = 8;
/// Bytes of a record header.
const RECORD_HEADER: u64 = 8;
/// Largest payload accepted on recovery (a larger length field is a corrupt one).
const MAX_PAYLOAD: u32 = 16 << 20;
/// The subdirectory where segments and copies that recovery could not fully read are kept.
pub const QUARANTINE: &str = "quarantine";

/// Why an append or open failed.
#[derive(Debug, thiserror::Error)]
pub enum JournalError {
    /// The append would cross the disk bound.
    #[error("journal full: {bytes} of {max_bytes} bytes used, record of {record} bytes refused")]
    Full {
        /// Bytes on disk.
        bytes: u64,
        /// The bound.
        max_bytes: u64,
        /// The refused record's size.
        record: u64,
    },
    /// A file-system error.
    #[error("journal i/o: {0}")]
    Io(#[from] std::io::Error),
    /// The newest segment's id has no successor (a segment file named `ffffffffffffffff`).
    #[error("journal segment id {0:#x} has no successor: move the journal directory aside")]
    SegmentIdsExhausted(u64),
}

/// One journaled, unacknowledged batch.
#[derive(Debug, Clone)]
struct Pending {
    payload: Vec<u8>,
    transitions: u64,
    segment: u64,
    sent_at: Option<Instant>,
}

/// One segment file.
#[derive(Debug)]
struct Segment {
    id: u64,
    bytes: u64,
    live: usize,
    /// The runs it holds records of.
    runs: BTreeSet<u64>,
}

/// What a journal holds and has done.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct JournalCounters {
    /// Batches recovered from disk at open.
    pub recovered_batches: u64,
    /// Bytes of torn tails cut off at open.
    pub torn_bytes: u64,
    /// Records skipped at open (bad CRC, undecodable, or an unreadable rest of a segment).
    pub corrupt_records: u64,
    /// Bytes of those records.
    pub corrupt_bytes: u64,
    /// Segments moved to `quarantine/` unread (another format, a bad header).
    pub quarantined_segments: u64,
    /// Batches found at open that the acknowledged watermark covers: not resent.
    pub settled_batches: u64,
    /// A watermark that could not be read at open (everything on disk is then resent).
    pub unreadable_watermarks: u64,
    /// Recovered batches of an earlier wire schema, upgraded to the current one.
    pub upgraded_batches: u64,
    /// Appends refused at the bound.
    pub refused_appends: u64,
    /// Batches acknowledged.
    pub acked_batches: u64,
    /// Transitions acknowledged.
    pub acked_transitions: u64,
    /// Acknowledgements that deleted nothing: not durable (an `--ephemeral` learner), or
    /// from another learner than the trusted one.
    pub untrusted_acks: u64,
    /// Acknowledgements of an epoch older than the trusted learner's newest.
    pub stale_epoch_acks: u64,
    /// Times the trusted learner came back with a new epoch (it lost or replaced its state).
    pub epoch_changes: u64,
}

/// The journal. Not shared: one thread owns it.
#[derive(Debug)]
pub struct Journal {
    dir: PathBuf,
    max_bytes: u64,
    segment_bytes: u64,
    fsync: bool,
    segments: VecDeque<Segment>,
    active: Option<File>,
    bytes: u64,
    pending: BTreeMap<(u64, u64), Pending>,
    watermark: Watermark,
    trust: LearnerTrust,
    pub counters: JournalCounters,
}

fn segment_path(dir: &Path, id: u64) -> PathBuf {
    dir.join(format!("{id:016x}.seg"))
}

impl Journal {
    /// Opens (creating) the journal in `dir`, recovering every intact batch and cutting off
    /// torn tails.
    pub fn open(
        dir: &Path,
        max_bytes: u64,
        segment_bytes: u64,
        fsync: bool,
    ) -> Result<Self, JournalError> {
        fs::create_dir_all(dir)?;
        if keyexprs::fault_armed!("journal_delete_on_open") {
            for e in fs::read_dir(dir)?.filter_map(|e| e.ok()) {
                if e.path().extension().is_some_and(|x| x == "seg") {
                    fs::remove_file(e.path())?;
                }
            }
        }
        let mut ids: Vec<u64> = fs::read_dir(dir)?
            .filter_map(|e| e.ok())
            .filter_map(|e| {
                let name = e.file_name().into_string().ok()?;
                u64::from_str_radix(name.strip_suffix(".seg")?, 16).ok()
            })
            .collect();
        ids.sort_unstable();
        let mut j = Journal {
            dir: dir.to_owned(),
            max_bytes,
            segment_bytes,
            fsync,
            segments: VecDeque::new(),
            active: None,
            bytes: 0,
            pending: BTreeMap::new(),
            watermark: Watermark::new(),
            trust: LearnerTrust::load(dir, DEFAULT_TRUSTED_LEARNER),
            counters: JournalCounters::default(),
        };
        match Watermark::load(dir) {
            Ok(w) => j.watermark = w,
            Err(why) => {
                tracing::error!("journal watermark unreadable, resending everything: {why}");
                j.counters.unreadable_watermarks += 1;
            }
        }
        for id in ids {
            j.recover_segment(id)?;
        }
        j.delete_settled_segments()?;
        j.store_watermark(false)?;
        Ok(j)
    }

    /// Appends one encoded batch (`run_id`, `seq` as it names them), durably.
    pub fn append(
        &mut self,
        run_id: u64,
        seq: u64,
        transitions: u64,
        payload: &[u8],
    ) -> Result<(), JournalError> {
        if keyexprs::fault_armed!("journal_enospc") {
            return Err(std::io::Error::from_raw_os_error(libc::ENOSPC).into());
        }
        let record = RECORD_HEADER + payload.len() as u64;
        let needs_new = match (&self.active, self.segments.back()) {
            (Some(_), Some(s)) => s.bytes + record > self.segment_bytes && s.bytes > SEGMENT_HEADER,
            _ => true,
        };
        let extra = if needs_new { SEGMENT_HEADER } else { 0 };
        if self.bytes + extra + record > self.max_bytes {
            self.counters.refused_appends += 1;
            return Err(JournalError::Full {
                bytes: self.bytes,
                max_bytes: self.max_bytes,
                record,
            });
        }
        if needs_new {
            self.open_segment()?;
        }
        let mut buf = Vec::with_capacity(record as usize);
        buf.extend_from_slice(&(payload.len() as u32).to_le_bytes());
        buf.extend_from_slice(&crc32fast::hash(payload).to_le_bytes());
        buf.extend_from_slice(payload);
        let file = self.active.as_mut().expect("a segment is open");
        file.write_all(&buf)?;
        if self.fsync {
            file.sync_data()?;
        }
        let seg = self.segments.back_mut().expect("a segment is open");
        seg.bytes += record;
        seg.live += 1;
        seg.runs.insert(run_id);
        let segment = seg.id;
        self.bytes += record;
        self.pending.insert(
            (run_id, seq),
            Pending {
                payload: payload.to_vec(),
                transitions,
                segment,
                sent_at: Some(Instant::now()),
            },
        );
        Ok(())
    }

    fn open_segment(&mut self) -> Result<(), JournalError> {
        let id = match self.segments.back() {
            None => 0,
            Some(s) => {
                s.id.checked_add(1)
                    .ok_or(JournalError::SegmentIdsExhausted(s.id))?
            }
        };
        let path = segment_path(&self.dir, id);
        let mut f = OpenOptions::new()
            .create_new(true)
            .append(true)
            .open(&path)?;
        let mut header = MAGIC.to_vec();
        header.extend_from_slice(&JOURNAL_FORMAT.to_le_bytes());
        f.write_all(&header)?;
        f.sync_all()?;
        sync_dir(&self.dir)?;
        self.bytes += SEGMENT_HEADER;
        self.segments.push_back(Segment {
            id,
            bytes: SEGMENT_HEADER,
            live: 0,
            runs: BTreeSet::new(),
        });
        self.active = Some(f);
        Ok(())
    }

    /// Trusts the learner with node id `learner_id` (default [`DEFAULT_TRUSTED_LEARNER`])
    /// to delete records ([`trust`]).
    pub fn trust_learner(&mut self, learner_id: &str) {
        self.trust = LearnerTrust::load(&self.dir, learner_id);
    }

    /// Applies the learner's acknowledgement, if it is trusted ([`trust`]): frees every batch
    /// of each run up to its highest contiguous sequence number, deletes segments left with
    /// none, and moves the persisted watermark ([`watermark`]).
    pub fn ack(&mut self, ack: &Ack) -> Result<(), JournalError> {
        let (verdict, new_epoch) = self.trust.judge(ack)?;
        self.counters.epoch_changes += u64::from(new_epoch);
        let counter = match verdict {
            AckVerdict::Trusted => None,
            AckVerdict::NotDurable | AckVerdict::OtherLearner => {
                Some(&mut self.counters.untrusted_acks)
            }
            AckVerdict::StaleEpoch => Some(&mut self.counters.stale_epoch_acks),
        };
        if let Some(n) = counter {
            *n += 1;
            if *n == 1 {
                tracing::warn!(
                    "journal: an acknowledgement from learner {:?} (epoch {:#x}) deletes \
                     nothing: {verdict:?}; records stay until the trusted learner holds them \
                     durably",
                    ack.learner_id,
                    ack.epoch
                );
            }
            return Ok(());
        }
        let mut moved = false;
        for r in &ack.runs {
            if self.segments.iter().any(|s| s.runs.contains(&r.run_id)) {
                moved |= self.watermark.raise(r.run_id, r.highest_contiguous_seq);
            }
            let covered: Vec<(u64, u64)> = self
                .pending
                .range((r.run_id, 0)..=(r.run_id, r.highest_contiguous_seq))
                .map(|(k, _)| *k)
                .collect();
            for k in covered {
                if let Some(p) = self.pending.remove(&k) {
                    self.counters.acked_batches += 1;
                    self.counters.acked_transitions += p.transitions;
                    if let Some(s) = self.segments.iter_mut().find(|s| s.id == p.segment) {
                        // Each pending record counted once in its segment's `live`.
                        debug_assert!(s.live > 0, "segment {} live count", s.id);
                        s.live = s.live.saturating_sub(1);
                    }
                }
            }
        }
        self.delete_settled_segments()?;
        self.store_watermark(moved)
    }

    /// Forgets the watermark of runs no longer on disk, and writes it if that or an
    /// acknowledgement (`moved`) changed it.
    fn store_watermark(&mut self, moved: bool) -> Result<(), JournalError> {
        let on_disk: BTreeSet<u64> = self
            .segments
            .iter()
            .flat_map(|s| s.runs.iter().copied())
            .collect();
        if self.watermark.keep_runs(&on_disk) || moved {
            self.watermark.store(&self.dir)?;
        }
        Ok(())
    }

    /// Deletes every segment with no unacknowledged record, except the one being appended to.
    fn delete_settled_segments(&mut self) -> Result<(), JournalError> {
        let active = self.active.as_ref().and(self.segments.back().map(|s| s.id));
        let mut deleted = false;
        let mut kept = VecDeque::with_capacity(self.segments.len());
        for s in self.segments.drain(..) {
            if s.live == 0 && Some(s.id) != active {
                fs::remove_file(segment_path(&self.dir, s.id))?;
                self.bytes -= s.bytes;
                deleted = true;
            } else {
                kept.push_back(s);
            }
        }
        self.segments = kept;
        if deleted {
            sync_dir(&self.dir)?;
        }
        Ok(())
    }

    /// The batches to (re)send: never sent by this process, or last sent before
    /// `now - after` (all of them for `after = 0`). Marks them sent at `now`.
    pub fn due(&mut self, now: Instant, after: Duration) -> Vec<Vec<u8>> {
        self.pending
            .values_mut()
            .filter(|p| {
                p.sent_at
                    .is_none_or(|t| now.saturating_duration_since(t) >= after)
            })
            .map(|p| {
                p.sent_at = Some(now);
                p.payload.clone()
            })
            .collect()
    }

    /// The lowest unacknowledged sequence number of `run_id`, if any.
    pub fn lowest_pending(&self, run_id: u64) -> Option<u64> {
        self.pending
            .range((run_id, 0)..=(run_id, u64::MAX))
            .next()
            .map(|(k, _)| k.1)
    }

    /// Bytes on disk.
    pub fn bytes(&self) -> u64 {
        self.bytes
    }

    /// The bound.
    pub fn max_bytes(&self) -> u64 {
        self.max_bytes
    }

    /// Unacknowledged batches.
    pub fn unacked_batches(&self) -> u64 {
        self.pending.len() as u64
    }

    /// Transitions in unacknowledged batches.
    pub fn unacked_transitions(&self) -> u64 {
        self.pending.values().map(|p| p.transitions).sum()
    }

    /// Whether a record of `record_bytes` (plus a segment header) still fits.
    pub fn has_room(&self, record_bytes: u64) -> bool {
        self.bytes + SEGMENT_HEADER + RECORD_HEADER + record_bytes <= self.max_bytes
    }
}

mod recovery;
mod store;
#[cfg(test)]
mod tests;
pub mod trust;
pub mod watermark;
