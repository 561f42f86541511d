//! The `.snakelog` recording format: what `snakectl record` writes and `snakectl replay` reads.
//!
//! ```text
//! file   := MAGIC (8 bytes "SNAKELOG") | format version (u16 LE) | frame(header) | frame(entry)*
//! frame  := body length (u32 LE) | CRC-32 of body (u32 LE) | body
//! header := postcard LogHeader      entry := postcard Entry
//! ```
//!
//! Entries hold the payloads exactly as they came off the wire (postcard `TransitionBatch` or
//! `Policy` of the keyexprs contract) with the key they came on, so a replay feeds the same
//! bytes through the same decoder and de-duplication as the live learner. Frames are only
//! appended: a recorder that crashes leaves every complete frame readable and at most one
//! torn frame at the end, which the reader reports and skips. A CRC mismatch is corruption
//! and is refused. The version is read before anything else, so a log of another format
//! version is refused with a message naming both versions.

use serde::{Deserialize, Serialize};
use std::fs::File;
use std::io::{self, BufReader, BufWriter, Read, Write};
use std::path::{Path, PathBuf};
use thiserror::Error;

/// The first bytes of every log.
pub const MAGIC: &[u8; 8] = b"SNAKELOG";
/// The format version this build writes and reads; bumped with any incompatible change.
pub const FORMAT_VERSION: u16 = 1;
/// No frame body is larger (a corrupt length must not allocate gigabytes).
pub const MAX_FRAME_BYTES: u32 = 64 << 20;

/// Why a log cannot be read.
#[derive(Debug, Error)]
pub enum LogError {
    /// Reading or writing the file failed.
    #[error("{path}: {source}")]
    Io {
        /// The log file.
        path: PathBuf,
        /// The I/O error.
        source: io::Error,
    },
    /// The file does not start with [`MAGIC`].
    #[error("{0}: not a snakelog file (no SNAKELOG magic)")]
    NotALog(PathBuf),
    /// The log is of another format version.
    #[error("{path}: snakelog format version {got}; this snakectl reads version {FORMAT_VERSION} only (record it again, or replay it with a snakectl of version {got})")]
    IncompatibleVersion {
        /// The log file.
        path: PathBuf,
        /// The version it carries.
        got: u16,
    },
    /// A frame's CRC, length or body is wrong before the end of the file.
    #[error("{path}: corrupt frame at byte {offset}: {reason}")]
    Corrupt {
        /// The log file.
        path: PathBuf,
        /// Where the frame starts.
        offset: u64,
        /// What is wrong.
        reason: String,
    },
}

/// What the recording is of, written once at the start.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct LogHeader {
    /// The fleet recorded.
    pub fleet: String,
    /// Wall-clock start of the recording, ms since the Unix epoch.
    pub started_unix_ms: u64,
    /// The program that wrote it (`snakectl 0.1.0`).
    pub writer: String,
}

/// What an entry holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum EntryKind {
    /// A `TransitionBatch` payload from `transitions/<source>/<worker>`.
    Transitions,
    /// A `Policy` payload from `policy`.
    Policy,
}

/// One recorded sample.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Entry {
    /// Milliseconds since the recording started.
    pub t_ms: u64,
    /// What the payload is.
    pub kind: EntryKind,
    /// The key expression it arrived on.
    pub key: String,
    /// The payload bytes as received.
    pub payload: Vec<u8>,
}

fn io_err(path: &Path) -> impl FnOnce(io::Error) -> LogError + '_ {
    move |source| LogError::Io {
        path: path.to_owned(),
        source,
    }
}

/// Appends frames to a new log.
pub struct LogWriter {
    path: PathBuf,
    out: BufWriter<File>,
    /// Entries written.
    pub entries: u64,
    /// Bytes written, header included.
    pub bytes: u64,
}

impl LogWriter {
    /// Creates `path` (refusing to overwrite an existing file unless `overwrite`) and writes
    /// the magic, the version and the header, synced to disk.
    pub fn create(path: &Path, header: &LogHeader, overwrite: bool) -> Result<Self, LogError> {
        let file = if overwrite {
            File::create(path)
        } else {
            File::options().write(true).create_new(true).open(path)
        }
        .map_err(io_err(path))?;
        let mut w = LogWriter {
            path: path.to_owned(),
            out: BufWriter::new(file),
            entries: 0,
            bytes: 0,
        };
        let mut start = MAGIC.to_vec();
        start.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
        w.write_raw(&start)?;
        w.frame(&postcard::to_allocvec(header).map_err(|e| bad_body(path, e))?)?;
        w.sync()?;
        Ok(w)
    }

    /// Appends one entry (buffered: [`LogWriter::flush`] or [`LogWriter::sync`] to persist).
    pub fn append(&mut self, entry: &Entry) -> Result<(), LogError> {
        let body = postcard::to_allocvec(entry).map_err(|e| bad_body(&self.path, e))?;
        self.frame(&body)?;
        self.entries += 1;
        Ok(())
    }

    /// Hands the buffered frames to the OS (they survive a crash of this process).
    pub fn flush(&mut self) -> Result<(), LogError> {
        self.out.flush().map_err(io_err(&self.path))
    }

    /// Flushes and fsyncs (the frames survive a crash of the machine).
    pub fn sync(&mut self) -> Result<(), LogError> {
        self.flush()?;
        self.out.get_ref().sync_data().map_err(io_err(&self.path))
    }

    fn frame(&mut self, body: &[u8]) -> Result<(), LogError> {
        let len = u32::try_from(body.len())
            .ok()
            .filter(|&n| n <= MAX_FRAME_BYTES)
            .ok_or_else(|| LogError::Corrupt {
                path: self.path.clone(),
                offset: self.bytes,
                reason: format!("entry of {} bytes exceeds {MAX_FRAME_BYTES}", body.len()),
            })?;
        let mut head = [0u8; 8];
        head[..4].copy_from_slice(&len.to_le_bytes());
        head[4..].copy_from_slice(&crc32fast::hash(body).to_le_bytes());
        self.write_raw(&head)?;
        self.write_raw(body)
    }

    fn write_raw(&mut self, bytes: &[u8]) -> Result<(), LogError> {
        self.out.write_all(bytes).map_err(io_err(&self.path))?;
        self.bytes += bytes.len() as u64;
        Ok(())
    }
}

fn bad_body(path: &Path, e: postcard::Error) -> LogError {
    LogError::Corrupt {
        path: path.to_owned(),
        offset: 0,
        reason: e.to_string(),
    }
}

/// Reads a log front to back.
pub struct LogReader<R> {
    path: PathBuf,
    input: R,
    offset: u64,
    /// The header.
    pub header: LogHeader,
    /// Bytes of a torn last frame (a recorder crash), once the end is reached.
    pub torn_bytes: u64,
    done: bool,
}

impl LogReader<BufReader<File>> {
    /// Opens `path` and reads its magic, version and header.
    pub fn open(path: &Path) -> Result<Self, LogError> {
        let file = File::open(path).map_err(io_err(path))?;
        LogReader::new(path, BufReader::new(file))
    }
}

/// The result of reading one frame.
enum Frame {
    Body(Vec<u8>),
    End,
}

impl<R: Read> LogReader<R> {
    /// Reads the magic, version and header from `input` (`path` names it in errors).
    pub fn new(path: &Path, mut input: R) -> Result<Self, LogError> {
        let mut start = [0u8; 10];
        let got = read_full(&mut input, &mut start).map_err(io_err(path))?;
        if got < MAGIC.len() || &start[..8] != MAGIC {
            return Err(LogError::NotALog(path.to_owned()));
        }
        if got < start.len() {
            return Err(corrupt(path, 8, "file ends inside the format version"));
        }
        let version = u16::from_le_bytes([start[8], start[9]]);
        if version != FORMAT_VERSION {
            return Err(LogError::IncompatibleVersion {
                path: path.to_owned(),
                got: version,
            });
        }
        let mut r = LogReader {
            path: path.to_owned(),
            input,
            offset: start.len() as u64,
            header: LogHeader {
                fleet: String::new(),
                started_unix_ms: 0,
                writer: String::new(),
            },
            torn_bytes: 0,
            done: false,
        };
        let at = r.offset;
        match r.frame()? {
            Frame::Body(b) => {
                r.header = postcard::from_bytes(&b)
                    .map_err(|e| corrupt(path, at, &format!("header: {e}")))?;
            }
            Frame::End => return Err(corrupt(path, at, "no header")),
        }
        Ok(r)
    }

    /// The next entry; `None` at the end (a torn last frame is counted in `torn_bytes`).
    pub fn next_entry(&mut self) -> Result<Option<Entry>, LogError> {
        if self.done {
            return Ok(None);
        }
        let at = self.offset;
        match self.frame() {
            Ok(Frame::Body(b)) => postcard::from_bytes(&b)
                .map(Some)
                .map_err(|e| corrupt(&self.path, at, &format!("entry: {e}"))),
            Ok(Frame::End) => {
                self.done = true;
                Ok(None)
            }
            Err(e) => {
                self.done = true;
                Err(e)
            }
        }
    }

    fn frame(&mut self) -> Result<Frame, LogError> {
        let at = self.offset;
        let mut head = [0u8; 8];
        let got = read_full(&mut self.input, &mut head).map_err(io_err(&self.path))?;
        if got < head.len() {
            self.torn_bytes = got as u64;
            return Ok(Frame::End);
        }
        let len = u32::from_le_bytes([head[0], head[1], head[2], head[3]]);
        let crc = u32::from_le_bytes([head[4], head[5], head[6], head[7]]);
        if len > MAX_FRAME_BYTES {
            return Err(corrupt(
                &self.path,
                at,
                &format!("length {len} exceeds {MAX_FRAME_BYTES}"),
            ));
        }
        let mut body = vec![0u8; len as usize];
        let got = read_full(&mut self.input, &mut body).map_err(io_err(&self.path))?;
        if got < body.len() {
            self.torn_bytes = (head.len() + got) as u64;
            return Ok(Frame::End);
        }
        if crc32fast::hash(&body) != crc {
            return Err(corrupt(&self.path, at, "CRC mismatch"));
        }
        self.offset += (head.len() + body.len()) as u64;
        Ok(Frame::Body(body))
    }
}

fn corrupt(path: &Path, offset: u64, reason: &str) -> LogError {
    LogError::Corrupt {
        path: path.to_owned(),
        offset,
        reason: reason.to_owned(),
    }
}

/// Reads until `buf` is full or the input ends; returns the bytes read.
fn read_full(input: &mut impl Read, buf: &mut [u8]) -> io::Result<usize> {
    let mut n = 0;
    while n < buf.len() {
        match input.read(&mut buf[n..]) {
            Ok(0) => break,
            Ok(k) => n += k,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(n)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn header() -> LogHeader {
        LogHeader {
            fleet: "f".into(),
            started_unix_ms: 5,
            writer: "test".into(),
        }
    }

    fn entry(i: u64) -> Entry {
        Entry {
            t_ms: i,
            kind: if i.is_multiple_of(3) {
                EntryKind::Policy
            } else {
                EntryKind::Transitions
            },
            key: format!("snake/f/v1/transitions/sim/w{i}"),
            payload: (0..(i * 7 % 50) as u8).collect(),
        }
    }

    fn written(n: u64) -> Vec<u8> {
        let dir = std::env::temp_dir().join(format!("snakelog-{}-{n}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("t.snakelog");
        let _ = std::fs::remove_file(&path);
        let mut w = LogWriter::create(&path, &header(), false).unwrap();
        for i in 0..n {
            w.append(&entry(i)).unwrap();
        }
        w.sync().unwrap();
        assert!(
            LogWriter::create(&path, &header(), false).is_err(),
            "overwrote"
        );
        let bytes = std::fs::read(&path).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
        bytes
    }

    /// The entries, the torn tail and the end of the last whole frame.
    fn read_all(bytes: &[u8]) -> Result<(Vec<Entry>, u64, u64), LogError> {
        let mut r = LogReader::new(Path::new("mem"), bytes)?;
        let mut out = Vec::new();
        while let Some(e) = r.next_entry()? {
            out.push(e);
        }
        Ok((out, r.torn_bytes, r.offset))
    }

    #[test]
    fn round_trips() {
        let bytes = written(20);
        let (entries, torn, end) = read_all(&bytes).unwrap();
        assert_eq!(entries, (0..20).map(entry).collect::<Vec<_>>());
        assert_eq!((torn, end), (0, bytes.len() as u64));
    }

    #[test]
    fn every_truncation_leaves_a_readable_prefix() {
        let bytes = written(6);
        let full = read_all(&bytes).unwrap().0;
        let header_end = LogReader::new(Path::new("mem"), &bytes[..]).unwrap().offset as usize;
        for cut in header_end..bytes.len() {
            let (prefix, torn, end) = read_all(&bytes[..cut]).unwrap();
            assert!(prefix.len() < full.len(), "cut {cut}");
            assert_eq!(prefix[..], full[..prefix.len()], "cut {cut}");
            assert_eq!(
                end + torn,
                cut as u64,
                "cut {cut}: every byte is a frame or the torn tail"
            );
        }
    }

    #[test]
    fn another_version_is_refused_by_name() {
        let mut bytes = written(2);
        bytes[8..10].copy_from_slice(&7u16.to_le_bytes());
        let err = read_all(&bytes).unwrap_err();
        assert!(matches!(err, LogError::IncompatibleVersion { got: 7, .. }));
        let msg = err.to_string();
        assert!(
            msg.contains("version 7") && msg.contains("reads version 1"),
            "{msg}"
        );
        assert!(matches!(
            read_all(b"NOTALOG!\x01\x00"),
            Err(LogError::NotALog(_))
        ));
    }

    #[test]
    fn a_flipped_byte_is_corruption_not_data() {
        let mut bytes = written(3);
        let n = bytes.len();
        bytes[n - 2] ^= 0x40;
        assert!(matches!(read_all(&bytes), Err(LogError::Corrupt { .. })));
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

        /// Fuzz: arbitrary bytes after a valid start never panic and never allocate past
        /// the frame bound.
        #[test]
        fn garbage_never_panics(tail in proptest::collection::vec(any::<u8>(), 0..256)) {
            let mut bytes = written(1);
            bytes.truncate(10);
            bytes.extend_from_slice(&tail);
            let _ = read_all(&bytes);
        }

        /// Fuzz: flipping any bit of a valid log gives an error or a prefix of its entries.
        #[test]
        fn flipped_bits_give_an_error_or_a_prefix(at in any::<prop::sample::Index>(), bit in 0u8..8) {
            let good = written(4);
            let full = read_all(&good).unwrap().0;
            let mut bytes = good.clone();
            let i = at.index(bytes.len());
            bytes[i] ^= 1 << bit;
            if let Ok((entries, _, _)) = read_all(&bytes) {
                prop_assert!(entries.len() <= full.len());
                prop_assert_eq!(&entries[..], &full[..entries.len()]);
            }
        }
    }
}
