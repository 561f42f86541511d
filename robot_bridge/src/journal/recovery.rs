//! Recovery at open: reading a segment back, record by record, without ever destroying
//! what cannot be read (the rules are in the [`super`] docs, "Recovery never destroys
//! data").

use super::{
    segment_path, Journal, JournalError, Pending, Segment, JOURNAL_FORMAT, MAGIC, MAX_PAYLOAD,
    QUARANTINE, RECORD_HEADER, SEGMENT_HEADER,
};
use crate::durable::{remove_durably, sync_dir};
use keyexprs::{decode, upgrade_batch, TransitionBatch};
use std::borrow::Cow;
use std::collections::btree_map::Entry;
use std::collections::BTreeSet;
use std::fs::{self, File, OpenOptions};
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

impl Journal {
    /// Reads segment `id` and keeps its intact records. A segment whose header is not ours
    /// (another format version, no magic) is quarantined unread; a record with a bad CRC or
    /// a payload that does not decode is skipped by its length, and the rest is read; a
    /// torn tail (a record the crash cut short) is cut off. Whatever is skipped or cut,
    /// except a plain torn tail, is first copied to `quarantine/` and counted.
    pub(super) fn recover_segment(&mut self, id: u64) -> Result<(), JournalError> {
        let path = segment_path(&self.dir, id);
        let mut data = Vec::new();
        File::open(&path)?.read_to_end(&mut data)?;
        match check_header(&data) {
            Header::Ours => {}
            Header::Torn => {
                // A crash while the header was written: the segment holds nothing.
                tracing::warn!("journal {}: removing a torn segment header", path.display());
                self.counters.torn_bytes += data.len() as u64;
                return remove_durably(&path).map_err(Into::into);
            }
            Header::Foreign(why) => {
                let to = self.quarantine(&path, None)?;
                tracing::error!(
                    "journal {}: {why}; moved unread to {}",
                    path.display(),
                    to.display()
                );
                self.counters.quarantined_segments += 1;
                return Ok(());
            }
        }
        let mut at = SEGMENT_HEADER as usize;
        let mut live = 0usize;
        let mut runs = BTreeSet::new();
        let mut lost_here = 0u64;
        let end = loop {
            let (len, record) = match parse_record(&data[at..]) {
                Record::End => break at,
                Record::Torn => {
                    let cut = data.len() - at;
                    tracing::warn!(
                        "journal {}: cutting off a torn tail of {cut} bytes",
                        path.display()
                    );
                    self.counters.torn_bytes += cut as u64;
                    break at;
                }
                Record::Unreadable => {
                    let rest = (data.len() - at) as u64;
                    tracing::error!(
                        "journal {}: an impossible record length at byte {at}: the segment's \
                         last {rest} bytes cannot be read",
                        path.display()
                    );
                    self.counters.corrupt_records += 1;
                    lost_here += rest;
                    break at;
                }
                Record::BadCrc(len) => (len, None),
                Record::Intact(len, payload) => (len, Some(payload)),
            };
            let read = record.map(|rec| {
                // The batch's identity, read from its current-schema form.
                upgrade_batch(rec).and_then(|payload| {
                    let b = decode::<TransitionBatch>(&payload)?;
                    let (key, transitions) = ((b.run_id, b.seq), b.transitions.len() as u64);
                    Ok((payload, key, transitions))
                })
            });
            match read {
                Some(Ok((_, key, _))) if self.watermark.covers(key.0, key.1) => {
                    runs.insert(key.0);
                    self.counters.settled_batches += 1;
                }
                Some(Ok((payload, key, transitions))) => {
                    runs.insert(key.0);
                    if matches!(payload, Cow::Owned(_)) {
                        self.counters.upgraded_batches += 1;
                    }
                    // A batch journaled twice (never by this journal) counts once, in the
                    // segment that holds it first.
                    if let Entry::Vacant(v) = self.pending.entry(key) {
                        v.insert(Pending {
                            payload: payload.into_owned(),
                            transitions,
                            segment: id,
                            sent_at: None,
                        });
                        live += 1;
                    }
                    self.counters.recovered_batches += 1;
                }
                Some(Err(e)) => {
                    tracing::error!(
                        "journal {}: the record at byte {at} has a good CRC but does not \
                         decode ({e}): skipped, {len} bytes lost",
                        path.display()
                    );
                    self.counters.corrupt_records += 1;
                    lost_here += len as u64;
                }
                None => {
                    tracing::error!(
                        "journal {}: the record at byte {at} has a bad CRC: skipped, {len} \
                         bytes lost",
                        path.display()
                    );
                    self.counters.corrupt_records += 1;
                    lost_here += len as u64;
                }
            }
            at += len;
        };
        if lost_here > 0 {
            let to = self.quarantine(&path, Some(&data))?;
            tracing::error!(
                "journal {}: {lost_here} corrupt bytes; the segment as found is kept in {}",
                path.display(),
                to.display()
            );
            self.counters.corrupt_bytes += lost_here;
        }
        if end == SEGMENT_HEADER as usize && live == 0 {
            return remove_durably(&path).map_err(Into::into);
        }
        if end < data.len() {
            let f = OpenOptions::new().write(true).open(&path)?;
            f.set_len(end as u64)?;
            f.sync_all()?;
        }
        self.bytes += end as u64;
        self.segments.push_back(Segment {
            id,
            bytes: end as u64,
            live,
            runs,
        });
        Ok(())
    }

    /// Moves the segment at `path` into `quarantine/` (or, with `copy`, writes those bytes
    /// there and leaves the segment in place), under a name no earlier quarantine used.
    fn quarantine(&self, path: &Path, copy: Option<&[u8]>) -> Result<PathBuf, JournalError> {
        let qdir = self.dir.join(QUARANTINE);
        fs::create_dir_all(&qdir)?;
        let name = path.file_name().unwrap_or_default().to_string_lossy();
        let to = (0u32..)
            .map(|n| qdir.join(format!("{name}.{n}")))
            .find(|p| !p.exists())
            .expect("a free quarantine name");
        match copy {
            Some(bytes) => {
                let mut f = File::create_new(&to)?;
                f.write_all(bytes)?;
                f.sync_all()?;
            }
            None => fs::rename(path, &to)?,
        }
        sync_dir(&qdir)?;
        sync_dir(&self.dir)?;
        Ok(to)
    }
}

/// What a segment's first bytes say.
#[derive(Debug, PartialEq, Eq)]
enum Header {
    /// Our magic and format.
    Ours,
    /// Shorter than a header and a prefix of ours: a crash while it was written.
    Torn,
    /// Not ours (why).
    Foreign(String),
}

fn check_header(data: &[u8]) -> Header {
    let mut ours = MAGIC.to_vec();
    ours.extend_from_slice(&JOURNAL_FORMAT.to_le_bytes());
    if data.len() < ours.len() {
        return if ours.starts_with(data) {
            Header::Torn
        } else {
            Header::Foreign("a segment shorter than its header, and not ours".into())
        };
    }
    if &data[..4] != MAGIC {
        return Header::Foreign("not a journal segment (no SNKJ magic)".into());
    }
    match u32::from_le_bytes([data[4], data[5], data[6], data[7]]) {
        JOURNAL_FORMAT => Header::Ours,
        v => Header::Foreign(format!(
            "journal format {v}, this bridge reads {JOURNAL_FORMAT} (a newer bridge wrote it?)"
        )),
    }
}

/// One record at the start of the rest of a segment.
#[derive(Debug, PartialEq, Eq)]
enum Record<'a> {
    /// Nothing left.
    End,
    /// An intact record: its total length and payload.
    Intact(usize, &'a [u8]),
    /// A record of a sane length whose CRC does not match: its total length.
    BadCrc(usize),
    /// A header or payload cut short by the end of the file.
    Torn,
    /// A length of 0 or above [`MAX_PAYLOAD`]: nothing after it can be framed.
    Unreadable,
}

/// Parses one record at the start of `data`.
fn parse_record(data: &[u8]) -> Record<'_> {
    if data.is_empty() {
        return Record::End;
    }
    if data.len() < RECORD_HEADER as usize {
        return Record::Torn;
    }
    let len = u32::from_le_bytes([data[0], data[1], data[2], data[3]]);
    let crc = u32::from_le_bytes([data[4], data[5], data[6], data[7]]);
    if len == 0 || len > MAX_PAYLOAD {
        return Record::Unreadable;
    }
    let end = RECORD_HEADER as usize + len as usize;
    match data.get(RECORD_HEADER as usize..end) {
        None => Record::Torn,
        Some(payload) if crc32fast::hash(payload) == crc => Record::Intact(end, payload),
        Some(_) => Record::BadCrc(end),
    }
}
