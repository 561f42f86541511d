//! The ingest log: the batches folded since the last snapshot, in the order they were folded,
//! and the policy versions published meanwhile, in files `FILE.log-<generation>` beside the
//! checkpoint `FILE`. Each record is framed `length u32 | CRC-32 u32 | body` (little-endian;
//! the body is a postcard [`LogRecord`]). A snapshot names the generation of the log that
//! follows it; replaying that log and the later ones through a fresh ingestor gives back the
//! state the learner acknowledged, since the same batches in the same order fold the same way.
//!
//! A torn tail (a crash mid-append: never synced, so never acknowledged) is cut off. A record
//! whose frame is whole but whose CRC or body is bad ends the replay of its file: the rest of
//! the file is kept aside as `FILE.log-<generation>.corrupt`, and its bytes are counted and
//! logged.

use serde::{Deserialize, Serialize};
use std::fs::{self, File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};

/// Bytes of a frame's header.
const FRAME_HEADER: usize = 8;
/// The most one record may hold: a batch at the Zenoh message bound, with its key.
const MAX_RECORD: usize = keyexprs::runtime::MAX_MESSAGE_BYTES + 4096;

/// One record of the ingest log.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub enum LogRecord {
    /// A batch the ingestor folded: the key it arrived on and its payload.
    Batch {
        /// The key expression.
        key: String,
        /// The encoded `TransitionBatch`.
        payload: Vec<u8>,
    },
    /// A policy version was published.
    Version(u64),
}

/// A batch record as written, borrowing (postcard encodes it exactly as [`LogRecord::Batch`]).
#[derive(Serialize)]
enum LogRecordRef<'a> {
    Batch { key: &'a str, payload: &'a [u8] },
    Version(u64),
}

/// Appends the framed record of batch `(key, payload)` to `out`.
pub fn frame_batch(out: &mut Vec<u8>, key: &str, payload: &[u8]) {
    frame(out, &LogRecordRef::Batch { key, payload });
}

/// Appends the framed record of policy version `v` to `out`.
pub fn frame_version(out: &mut Vec<u8>, v: u64) {
    frame(out, &LogRecordRef::Version(v));
}

fn frame(out: &mut Vec<u8>, record: &LogRecordRef<'_>) {
    let start = out.len();
    out.extend_from_slice(&[0; FRAME_HEADER]);
    // Serializing into a Vec cannot fail.
    let body = postcard::to_extend(record, std::mem::take(out)).unwrap_or_default();
    *out = body;
    let len = (out.len() - start - FRAME_HEADER) as u32;
    let crc = crc32fast::hash(&out[start + FRAME_HEADER..]);
    out[start..start + 4].copy_from_slice(&len.to_le_bytes());
    out[start + 4..start + 8].copy_from_slice(&crc.to_le_bytes());
}

/// The log of `generation` beside the checkpoint at `checkpoint`.
pub fn log_path(checkpoint: &Path, generation: u64) -> PathBuf {
    let mut p = checkpoint.as_os_str().to_owned();
    p.push(format!(".log-{generation}"));
    PathBuf::from(p)
}

/// The generations of the logs beside `checkpoint`, ascending.
pub fn generations(checkpoint: &Path) -> std::io::Result<Vec<u64>> {
    let dir = match checkpoint.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let Some(name) = checkpoint.file_name().and_then(|n| n.to_str()) else {
        return Ok(Vec::new());
    };
    let prefix = format!("{name}.log-");
    let mut out: Vec<u64> = match fs::read_dir(dir) {
        Ok(entries) => entries
            .filter_map(|e| e.ok()?.file_name().into_string().ok())
            .filter_map(|f| f.strip_prefix(&prefix)?.parse().ok())
            .collect(),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Vec::new(),
        Err(e) => return Err(e),
    };
    out.sort_unstable();
    Ok(out)
}

/// Removes the logs of generations below `keep_from`.
pub fn remove_before(checkpoint: &Path, keep_from: u64) -> std::io::Result<()> {
    for g in generations(checkpoint)? {
        if g < keep_from {
            fs::remove_file(log_path(checkpoint, g))?;
        }
    }
    Ok(())
}

/// What a replay read.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ReplayStats {
    /// Records replayed.
    pub records: u64,
    /// Bytes of torn tails cut off.
    pub torn_bytes: u64,
    /// Bytes kept aside after a bad record.
    pub corrupt_bytes: u64,
}

/// Reads the logs beside `checkpoint` from generation `from` on, in order, handing each
/// record to `on_record`; cuts off torn tails and keeps corrupt rests aside (see the module
/// docs).
pub fn replay(
    checkpoint: &Path,
    from: u64,
    mut on_record: impl FnMut(LogRecord),
) -> anyhow::Result<ReplayStats> {
    let mut stats = ReplayStats::default();
    for g in generations(checkpoint)?.into_iter().filter(|&g| g >= from) {
        let path = log_path(checkpoint, g);
        let data = fs::read(&path)?;
        let mut at = 0;
        let bad = loop {
            let rest = &data[at..];
            if rest.is_empty() {
                break None;
            }
            if rest.len() < FRAME_HEADER {
                break Some(false);
            }
            let len = u32::from_le_bytes(rest[..4].try_into()?) as usize;
            let crc = u32::from_le_bytes(rest[4..8].try_into()?);
            if len > MAX_RECORD {
                break Some(true);
            }
            let Some(body) = rest.get(FRAME_HEADER..FRAME_HEADER + len) else {
                break Some(false);
            };
            if crc32fast::hash(body) != crc {
                break Some(true);
            }
            match postcard::from_bytes::<LogRecord>(body) {
                Ok(r) => on_record(r),
                Err(_) => break Some(true),
            }
            stats.records += 1;
            at += FRAME_HEADER + len;
        };
        let Some(corrupt) = bad else { continue };
        let lost = (data.len() - at) as u64;
        if corrupt {
            let mut aside = path.as_os_str().to_owned();
            aside.push(".corrupt");
            fs::write(PathBuf::from(&aside), &data[at..])?;
            tracing::error!(
                "ingest log {}: a bad record at byte {at}; the {lost} bytes from it on are kept in \
                 {} and not replayed",
                path.display(),
                PathBuf::from(aside).display()
            );
            stats.corrupt_bytes += lost;
        } else {
            tracing::warn!(
                "ingest log {}: cutting off a torn tail of {lost} bytes",
                path.display()
            );
            stats.torn_bytes += lost;
        }
        let f = OpenOptions::new().write(true).open(&path)?;
        f.set_len(at as u64)?;
        f.sync_all()?;
    }
    Ok(stats)
}

/// The open log of one generation, appended to and synced by the [`StateStore`](super::StateStore).
#[derive(Debug)]
pub struct IngestLog {
    generation: u64,
    file: File,
    bytes: u64,
}

impl IngestLog {
    /// Creates (empty) the log of `generation` beside `checkpoint`.
    pub fn create(checkpoint: &Path, generation: u64) -> std::io::Result<IngestLog> {
        let file = OpenOptions::new()
            .create(true)
            .write(true)
            .truncate(true)
            .open(log_path(checkpoint, generation))?;
        Ok(IngestLog {
            generation,
            file,
            bytes: 0,
        })
    }

    /// Its generation.
    pub fn generation(&self) -> u64 {
        self.generation
    }

    /// Bytes in it.
    pub fn bytes(&self) -> u64 {
        self.bytes
    }

    /// Appends framed records and makes them durable (`fdatasync`). A log that was removed
    /// from its directory meanwhile is an error: what it holds would not survive a restart.
    pub fn append_synced(&mut self, frames: &[u8]) -> std::io::Result<()> {
        use std::os::unix::fs::MetadataExt;
        self.file.write_all(frames)?;
        self.file.sync_data()?;
        self.bytes += frames.len() as u64;
        if self.file.metadata()?.nlink() == 0 {
            return Err(std::io::Error::other(
                "the ingest log was removed from its directory",
            ));
        }
        Ok(())
    }
}
