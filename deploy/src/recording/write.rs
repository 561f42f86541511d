//! [`RecordingWriter`]: appends messages to a new recording, one chunk per flush.

use super::{
    ChannelKind, RecordingError, RecordingMeta, JSON_TOPIC_SUFFIX, METADATA_NAME, PROFILE,
};
use mcap::records::MessageHeader;
use mcap::write::{Metadata, NoSeek};
use mcap::{WriteOptions, Writer};
use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

type Sink = NoSeek<BufWriter<File>>;

/// Appends messages to a new recording. Chunks are closed only by [`Self::flush`], each
/// written whole after the ones before (the open chunk is held in memory: flush it before it
/// grows large, [`Self::open_chunk_bytes`]).
pub struct RecordingWriter {
    path: PathBuf,
    out: Writer<Sink>,
    /// A handle on the same file, for fsync.
    file: File,
    schemas: HashMap<ChannelKind, u16>,
    channels: HashMap<(ChannelKind, String), u16>,
    sequence: u32,
    open_chunk_bytes: u64,
    open_chunk_messages: u64,
    /// Messages written per channel topic (including those of a chunk not yet closed).
    pub per_channel: BTreeMap<String, u64>,
    /// Messages written.
    pub messages: u64,
    /// Chunks closed.
    pub chunks: u64,
}

impl RecordingWriter {
    /// Creates `path` (refusing to overwrite an existing file unless `overwrite`) and writes
    /// the header and the metadata record `meta`, synced to disk with the directory entry.
    pub fn create(
        path: &Path,
        meta: &RecordingMeta,
        overwrite: bool,
    ) -> Result<Self, RecordingError> {
        let io = |source| RecordingError::Io {
            path: path.to_owned(),
            source,
        };
        let file = if overwrite {
            File::create(path)
        } else {
            File::options().write(true).create_new(true).open(path)
        }
        .map_err(io)?;
        let sync_handle = file.try_clone().map_err(io)?;
        let options = WriteOptions::new()
            .profile(PROFILE)
            .library(format!("{} ({})", meta.writer, mcap::LIBRARY_IDENTIFIER))
            .compression(None)
            .chunk_size(None)
            .disable_seeking(true);
        let out = options
            .create(NoSeek::new(BufWriter::new(file)))
            .map_err(|e| mcap_err(path, e))?;
        let mut w = RecordingWriter {
            path: path.to_owned(),
            out,
            file: sync_handle,
            schemas: HashMap::new(),
            channels: HashMap::new(),
            sequence: 0,
            open_chunk_bytes: 0,
            open_chunk_messages: 0,
            per_channel: BTreeMap::new(),
            messages: 0,
            chunks: 0,
        };
        w.out
            .write_metadata(&Metadata {
                name: METADATA_NAME.to_owned(),
                metadata: meta.to_map(),
            })
            .map_err(|e| mcap_err(path, e))?;
        w.sync()?;
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            File::open(dir).and_then(|d| d.sync_all()).map_err(io)?;
        }
        Ok(w)
    }

    /// The topic of `kind`'s channel for a sample on `key`.
    pub fn topic(kind: ChannelKind, key: &str) -> String {
        match kind {
            ChannelKind::PolicyJson => format!("{key}{JSON_TOPIC_SUFFIX}"),
            _ => key.to_owned(),
        }
    }

    /// Appends one message on `kind`'s channel for `key` (declared, with its schema, on first
    /// use), logged at `log_time_ns` (ns since the Unix epoch). Buffered until the chunk is
    /// closed.
    pub fn write(
        &mut self,
        kind: ChannelKind,
        key: &str,
        log_time_ns: u64,
        data: &[u8],
    ) -> Result<(), RecordingError> {
        let channel_id = self.channel(kind, key)?;
        self.sequence = self.sequence.wrapping_add(1);
        let header = MessageHeader {
            channel_id,
            sequence: self.sequence,
            log_time: log_time_ns,
            publish_time: log_time_ns,
        };
        self.out
            .write_to_known_channel(&header, data)
            .map_err(|e| mcap_err(&self.path, e))?;
        *self.per_channel.entry(Self::topic(kind, key)).or_default() += 1;
        self.messages += 1;
        self.open_chunk_bytes += data.len() as u64;
        self.open_chunk_messages += 1;
        Ok(())
    }

    /// Messages waiting in the chunk not yet closed.
    pub fn open_chunk_messages(&self) -> u64 {
        self.open_chunk_messages
    }

    /// Payload bytes waiting in the chunk not yet closed.
    pub fn open_chunk_bytes(&self) -> u64 {
        self.open_chunk_bytes
    }

    fn channel(&mut self, kind: ChannelKind, key: &str) -> Result<u16, RecordingError> {
        if let Some(&id) = self.channels.get(&(kind, key.to_owned())) {
            return Ok(id);
        }
        let schema_id = match self.schemas.get(&kind) {
            Some(&id) => id,
            None => {
                let id = self
                    .out
                    .add_schema(
                        &kind.schema_name(),
                        kind.schema_encoding(),
                        &kind.schema_data(),
                    )
                    .map_err(|e| mcap_err(&self.path, e))?;
                self.schemas.insert(kind, id);
                id
            }
        };
        let metadata = BTreeMap::from([(
            "zenoh_encoding".to_owned(),
            kind.zenoh_encoding().to_owned(),
        )]);
        let id = self
            .out
            .add_channel(
                schema_id,
                &Self::topic(kind, key),
                kind.message_encoding(),
                &metadata,
            )
            .map_err(|e| mcap_err(&self.path, e))?;
        self.channels.insert((kind, key.to_owned()), id);
        Ok(id)
    }

    /// Closes the open chunk, if any, and hands it to the OS: a crash of this process then
    /// loses nothing written before.
    pub fn flush(&mut self) -> Result<(), RecordingError> {
        if self.open_chunk_messages > 0 {
            self.chunks += 1;
        }
        self.open_chunk_bytes = 0;
        self.open_chunk_messages = 0;
        self.out.flush().map_err(|e| mcap_err(&self.path, e))
    }

    /// [`Self::flush`], then fsync: what was written survives a crash of the machine.
    pub fn sync(&mut self) -> Result<(), RecordingError> {
        self.flush()?;
        self.file.sync_data().map_err(|source| RecordingError::Io {
            path: self.path.clone(),
            source,
        })
    }

    /// Bytes of the file so far (what the OS holds).
    pub fn bytes(&self) -> u64 {
        self.file.metadata().map_or(0, |m| m.len())
    }

    /// Closes the last chunk, writes the summary (indexes, per-channel statistics) and the
    /// footer, and fsyncs.
    pub fn finish(mut self) -> Result<u64, RecordingError> {
        self.flush()?;
        self.out.finish().map_err(|e| mcap_err(&self.path, e))?;
        let path = self.path.clone();
        let file = self.file;
        let mut sink = self.out.into_inner();
        let io = |source| RecordingError::Io {
            path: path.clone(),
            source,
        };
        sink.flush().map_err(io)?;
        file.sync_all().map_err(io)?;
        Ok(file.metadata().map_or(0, |m| m.len()))
    }
}

fn mcap_err(path: &Path, source: mcap::McapError) -> RecordingError {
    RecordingError::Mcap {
        path: path.to_owned(),
        source,
    }
}
