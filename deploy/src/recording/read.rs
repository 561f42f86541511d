//! [`RecordingReader`]: reads a recording front to back, a whole chunk at a time, without the
//! summary (which a crashed recorder never wrote).

use super::{ChannelKind, RecordingError, RecordingMeta, METADATA_NAME};
use keyexprs::SCHEMA_VERSION;
use mcap::read::ChunkReader;
use mcap::records::Record;
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};
use mcap::{parse_record, McapError};
use std::collections::{BTreeMap, HashMap, VecDeque};
use std::fs::File;
use std::io::{self, BufReader, Read};
use std::path::{Path, PathBuf};

/// No record (a chunk included) is larger: a corrupt length must not allocate gigabytes.
pub const MAX_RECORD_BYTES: usize = 256 << 20;

/// One recorded message of a snake-rl channel.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Recorded {
    /// What its channel carries.
    pub kind: ChannelKind,
    /// The channel's topic: the key it came on (the JSON policy's: the key and `?format=json`).
    pub topic: String,
    /// When the recorder received it, ns since the Unix epoch.
    pub log_time_ns: u64,
    /// The payload as received.
    pub data: Vec<u8>,
}

/// Reads a recording linearly: the metadata first, then each complete chunk's messages once
/// its CRC checks. A file that ends without its footer (a recorder that was killed) ends
/// cleanly after its last complete chunk, with [`Self::torn`] set.
pub struct RecordingReader {
    path: PathBuf,
    input: BufReader<File>,
    lin: LinearReader,
    schemas: HashMap<u16, (String, String)>,
    channels: HashMap<u16, (Option<ChannelKind>, String)>,
    queue: VecDeque<Recorded>,
    done: bool,
    /// What the recording is of.
    pub meta: RecordingMeta,
    /// Messages read per channel topic (every channel, snake-rl's or not).
    pub per_channel: BTreeMap<String, u64>,
    /// Messages read.
    pub messages: u64,
    /// Complete chunks read.
    pub chunks: u64,
    /// The file ended before its end magic, normally before its footer: a recorder that was
    /// killed before finishing it (what followed the last complete chunk, if anything, was
    /// skipped).
    pub torn: bool,
}

impl RecordingReader {
    /// Opens `path` and reads up to its metadata record.
    pub fn open(path: &Path) -> Result<Self, RecordingError> {
        let file = File::open(path).map_err(|source| RecordingError::Io {
            path: path.to_owned(),
            source,
        })?;
        let mut r = RecordingReader {
            path: path.to_owned(),
            input: BufReader::new(file),
            lin: LinearReader::new_with_options(
                LinearReaderOptions::default()
                    .with_emit_chunks(true)
                    .with_record_length_limit(MAX_RECORD_BYTES),
            ),
            schemas: HashMap::new(),
            channels: HashMap::new(),
            queue: VecDeque::new(),
            done: false,
            meta: placeholder(),
            per_channel: BTreeMap::new(),
            messages: 0,
            chunks: 0,
            torn: false,
        };
        let mut header = false;
        loop {
            match r.next_record()? {
                None if !header => return Err(RecordingError::NotMcap(path.to_owned())),
                Some(Record::Metadata(m)) if m.name == METADATA_NAME => {
                    r.meta = RecordingMeta::from_map(&m.metadata).map_err(|reason| {
                        RecordingError::BadMetadata {
                            path: path.to_owned(),
                            reason,
                        }
                    })?;
                    break;
                }
                Some(Record::Header(_)) => header = true,
                Some(Record::Metadata(_)) => {}
                Some(_) | None => {
                    return Err(r.bad_metadata(
                        "no snake-rl metadata record before the data (not a snakectl \
                         recording, or cut off before it)",
                    ))
                }
            }
        }
        if r.meta.schema_version != SCHEMA_VERSION {
            return Err(RecordingError::WrongSchema {
                path: path.to_owned(),
                what: "the recording (its metadata)".to_owned(),
                got: r.meta.schema_version,
            });
        }
        Ok(r)
    }

    fn bad_metadata(&self, reason: &str) -> RecordingError {
        RecordingError::BadMetadata {
            path: self.path.clone(),
            reason: reason.to_owned(),
        }
    }

    /// The next message of a snake-rl channel; `None` at the end of the data (a torn tail
    /// included: see [`Self::torn`]). Messages of other channels are counted and skipped.
    pub fn next_message(&mut self) -> Result<Option<Recorded>, RecordingError> {
        loop {
            if let Some(m) = self.queue.pop_front() {
                return Ok(Some(m));
            }
            match self.next_record()? {
                None => return Ok(None),
                Some(Record::Chunk { header, data }) => {
                    let records = ChunkReader::new(header, &data)
                        .and_then(|rs| rs.collect::<Result<Vec<_>, _>>())
                        .map_err(|e| self.mcap_err(e))?;
                    self.chunks += 1;
                    for rec in records {
                        self.take(rec)?;
                    }
                }
                Some(rec) => self.take(rec)?,
            }
        }
    }

    /// Files a schema or channel, or queues a message.
    fn take(&mut self, rec: Record<'_>) -> Result<(), RecordingError> {
        match rec {
            Record::Schema { header, .. } => {
                self.schemas
                    .insert(header.id, (header.name, header.encoding));
            }
            Record::Channel(c) => {
                let kind = match self.schemas.get(&c.schema_id) {
                    Some((name, _)) => {
                        ChannelKind::of(name, &c.message_encoding).map_err(|got| {
                            RecordingError::WrongSchema {
                                path: self.path.clone(),
                                what: format!("channel {:?} (schema {name})", c.topic),
                                got,
                            }
                        })?
                    }
                    None if c.schema_id == 0 => None,
                    None => {
                        return Err(self.mcap_err(McapError::UnknownSchema(c.topic, c.schema_id)))
                    }
                };
                self.channels.insert(c.id, (kind, c.topic));
            }
            Record::Message { header, data } => {
                let Some((kind, topic)) = self.channels.get(&header.channel_id) else {
                    return Err(self.mcap_err(McapError::UnknownChannel(
                        header.sequence,
                        header.channel_id,
                    )));
                };
                self.messages += 1;
                *self.per_channel.entry(topic.clone()).or_default() += 1;
                if let Some(kind) = *kind {
                    self.queue.push_back(Recorded {
                        kind,
                        topic: topic.clone(),
                        log_time_ns: header.log_time,
                        data: data.into_owned(),
                    });
                }
            }
            _ => {}
        }
        Ok(())
    }

    /// The next top-level record, owned; `None` after the end magic or at a torn tail.
    fn next_record(&mut self) -> Result<Option<Record<'static>>, RecordingError> {
        if self.done {
            return Ok(None);
        }
        loop {
            let need = match self.lin.next_event() {
                None => {
                    self.done = true;
                    return Ok(None);
                }
                Some(Ok(LinearReadEvent::ReadRequest(n))) => n,
                Some(Ok(LinearReadEvent::Record { opcode, data })) => {
                    let rec = parse_record(opcode, data).map(Record::into_owned);
                    return rec.map(Some).map_err(|e| self.mcap_err(e));
                }
                Some(Err(McapError::UnexpectedEof)) => {
                    self.done = true;
                    self.torn = true;
                    return Ok(None);
                }
                Some(Err(McapError::BadMagic)) => {
                    return Err(RecordingError::NotMcap(self.path.clone()))
                }
                Some(Err(e)) => return Err(self.mcap_err(e)),
            };
            let got = read_some(&mut self.input, self.lin.insert(need)).map_err(|source| {
                RecordingError::Io {
                    path: self.path.clone(),
                    source,
                }
            })?;
            self.lin.notify_read(got);
        }
    }

    fn mcap_err(&self, source: McapError) -> RecordingError {
        RecordingError::Mcap {
            path: self.path.clone(),
            source,
        }
    }
}

/// Reads into `buf`, retrying on interruption; 0 at the end of the file.
fn read_some(input: &mut impl Read, buf: &mut [u8]) -> io::Result<usize> {
    loop {
        match input.read(buf) {
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            r => return r,
        }
    }
}

/// The metadata before the record is read.
fn placeholder() -> RecordingMeta {
    RecordingMeta {
        fleet: String::new(),
        env: agents::envs::EnvKind::Grid,
        layout_seed: 0,
        sim_config: None,
        env_hash: 0,
        schema_version: 0,
        writer: String::new(),
        started_unix_ms: 0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::recording::RecordingWriter;
    use agents::envs::EnvArgs;

    const PER_CHUNK: u64 = 4;
    const CHUNKS: u64 = 3;

    fn temp(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("recording-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir.join(name)
    }

    /// A finished recording of [`CHUNKS`] chunks of [`PER_CHUNK`] messages (payloads of
    /// 0xAB bytes: the reader does not decode them).
    fn written(name: &str) -> Vec<u8> {
        let path = temp(name);
        let _ = std::fs::remove_file(&path);
        let meta = RecordingMeta::new("f", &EnvArgs::default(), 1).unwrap();
        let mut w = RecordingWriter::create(&path, &meta, false).unwrap();
        for c in 0..CHUNKS {
            for i in 0..PER_CHUNK {
                let key = format!("snake/f/v1/transitions/sim/w{i}");
                w.write(ChannelKind::Transitions, &key, c * 10 + i, &[0xAB; 40])
                    .unwrap();
            }
            w.flush().unwrap();
        }
        assert_eq!(w.chunks, CHUNKS);
        w.finish().unwrap();
        std::fs::read(&path).unwrap()
    }

    /// Messages, chunks and torn-ness of the recording `bytes`.
    fn read_all(bytes: &[u8], name: &str) -> Result<(u64, u64, bool), RecordingError> {
        let path = temp(name);
        std::fs::write(&path, bytes).unwrap();
        let mut r = RecordingReader::open(&path)?;
        let mut n = 0;
        while let Some(m) = r.next_message()? {
            assert_eq!(m.data, [0xAB; 40]);
            n += 1;
        }
        assert_eq!(n, r.messages);
        Ok((n, r.chunks, r.torn))
    }

    #[test]
    fn every_truncation_reads_exactly_the_complete_chunks_before_it() {
        let bytes = written("full.mcap");
        assert_eq!(
            read_all(&bytes, "r.mcap").unwrap(),
            (PER_CHUNK * CHUNKS, CHUNKS, false)
        );
        let (mut last, mut opened) = (0, 0);
        for cut in 0..bytes.len() {
            match read_all(&bytes[..cut], "cut.mcap") {
                Ok((n, chunks, torn)) => {
                    opened += 1;
                    assert!(torn, "cut {cut}");
                    assert_eq!(n, PER_CHUNK * chunks, "cut {cut}: only whole chunks");
                    assert!(chunks >= last && chunks <= CHUNKS, "cut {cut}");
                    last = chunks;
                }
                Err(RecordingError::NotMcap(_) | RecordingError::BadMetadata { .. }) => {
                    assert_eq!(opened, 0, "cut {cut}: a longer prefix opened before");
                }
                Err(e) => panic!("cut {cut}: {e}"),
            }
        }
        assert_eq!(last, CHUNKS, "the summary-less prefix holds every chunk");
    }

    #[test]
    fn a_flipped_byte_in_a_chunk_is_an_error_not_data() {
        let mut bytes = written("flip.mcap");
        let at = bytes.windows(40).position(|w| w == [0xAB; 40]).unwrap();
        bytes[at + 3] ^= 0x01;
        let err = read_all(&bytes, "flipped.mcap").unwrap_err();
        assert!(err.to_string().contains("CRC"), "{err}");
        assert!(matches!(
            read_all(b"SNAKELOG\x01\x00", "old.snakelog"),
            Err(RecordingError::NotMcap(_))
        ));
    }
}
