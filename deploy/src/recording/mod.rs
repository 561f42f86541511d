//! Recordings in [MCAP](https://mcap.dev): what `snakectl record` writes and `snakectl replay`
//! and `snakectl render --recording` read. Any MCAP reader opens them (Foxglove, the `mcap`
//! CLI, the Python `mcap` package).
//!
//! ```text
//! header (profile "snake-rl") | metadata "snake-rl" | chunk* | [data end | summary | footer]
//! ```
//!
//! - The **metadata record** `snake-rl` comes first and says what the recording is of
//!   ([`RecordingMeta`]): the fleet, the environment (`env`, `layout_seed`, and for the snake
//!   the whole sim config as JSON), its env-spec hash and the wire schema version. A reader
//!   rebuilds the environment from it and refuses a recording whose hash this build does not
//!   reproduce, or of another schema version.
//! - **One channel per key** (the topic is the key expression), each with a declared schema
//!   ([`ChannelKind`]): `transitions/...` and `policy` carry the postcard payloads exactly as
//!   they came off the wire (message encoding `postcard`, schema `keyexprs::TransitionBatch@v4`
//!   or `keyexprs::Policy@v4`), so a replay feeds the same bytes through the learner's own
//!   decoder and de-duplication; `policy?format=json` carries each policy again as JSON and
//!   `stats/...` the stats as published (message encoding `json`, schema encoding
//!   `jsonschema`), for viewers.
//! - **Crash safety.** The writer builds each chunk in memory and appends it whole
//!   (`disable_seeking`: nothing already written is ever rewritten), closes a chunk at every
//!   [`RecordingWriter::flush`] and fsyncs at [`RecordingWriter::sync`]. A recorder killed
//!   mid-run leaves every chunk it closed readable and at most one torn chunk at the end, with
//!   no summary or footer: [`RecordingReader`] reads the file linearly, checks each chunk's
//!   CRC before yielding its messages, and stops cleanly at the torn tail. A recording is a
//!   stream, so it is appended and fsynced rather than written atomically.

mod read;
mod write;

pub use read::{Recorded, RecordingReader};
pub use write::RecordingWriter;

use agents::envs::{EnvArgs, EnvKind};
use agents::model::EnvSpec;
use keyexprs::{WireMessage, SCHEMA_VERSION};
use sim::config::SimConfig;
use std::collections::BTreeMap;
use std::path::PathBuf;
use thiserror::Error;

/// The MCAP profile of a recording (its header record).
pub const PROFILE: &str = "snake-rl";
/// The name of the metadata record that says what a recording is of.
pub const METADATA_NAME: &str = "snake-rl";
/// The message encoding of the raw wire payloads.
pub const POSTCARD: &str = "postcard";
/// The schema encoding of the postcard channels: the schema's data is a text naming the type
/// and where its layout is documented (postcard is not self-describing).
pub const POSTCARD_LAYOUT: &str = "snake-rl/postcard-layout";
/// The suffix of the policy's JSON channel topic (the key of the JSON query).
pub const JSON_TOPIC_SUFFIX: &str = "?format=json";

/// Why a recording cannot be written or read.
#[derive(Debug, Error)]
pub enum RecordingError {
    /// Reading or writing the file failed.
    #[error("{path}: {source}")]
    Io {
        /// The recording.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The file does not start with the MCAP magic.
    #[error(
        "{0}: not an MCAP file (no MCAP magic); a .snakelog recording of an earlier snakectl \
         cannot be read: record it again"
    )]
    NotMcap(PathBuf),
    /// The MCAP library refused the file (corruption before its end).
    #[error("{path}: {source}")]
    Mcap {
        /// The recording.
        path: PathBuf,
        /// What the library says.
        source: mcap::McapError,
    },
    /// The recording has no (or a malformed) `snake-rl` metadata record.
    #[error("{path}: {reason}")]
    BadMetadata {
        /// The recording.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// The recording is of another wire schema version.
    #[error(
        "{path}: {what} is of wire schema version {got}; this snakectl reads version \
         {SCHEMA_VERSION} only (replay it with a snakectl of schema {got}, or record again)"
    )]
    WrongSchema {
        /// The recording.
        path: PathBuf,
        /// Where the version was found.
        what: String,
        /// The version it carries.
        got: u16,
    },
    /// The environment in the metadata does not give the env hash recorded with it.
    #[error(
        "{path}: env hash mismatch: the recording says {recorded:#018x}, its environment \
         ({env}) gives {computed:#018x} in this snakectl (recorded by another build, or edited)"
    )]
    EnvMismatch {
        /// The recording.
        path: PathBuf,
        /// The environment described.
        env: String,
        /// The hash in the metadata.
        recorded: u64,
        /// The hash this build computes.
        computed: u64,
    },
}

/// What a channel carries, from its schema name and encodings.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum ChannelKind {
    /// Postcard `TransitionBatch` payloads as received on `transitions/<source>/<worker>`.
    Transitions,
    /// Postcard `Policy` payloads as received on `policy`.
    Policy,
    /// The same policies as JSON (`Policy`'s field names), for viewers.
    PolicyJson,
    /// Stats JSON as received on `stats/<role>/<id>`.
    Stats,
}

impl ChannelKind {
    /// Every kind.
    pub const ALL: [ChannelKind; 4] = [
        ChannelKind::Transitions,
        ChannelKind::Policy,
        ChannelKind::PolicyJson,
        ChannelKind::Stats,
    ];

    /// The schema name: the Rust type and, for wire messages, the schema version.
    pub fn schema_name(self) -> String {
        match self {
            ChannelKind::Transitions => format!("keyexprs::TransitionBatch@v{SCHEMA_VERSION}"),
            ChannelKind::Policy | ChannelKind::PolicyJson => {
                format!("keyexprs::Policy@v{SCHEMA_VERSION}")
            }
            ChannelKind::Stats => "keyexprs::Stats@v1".to_owned(),
        }
    }

    /// The type part of the schema name (before `@`).
    fn type_name(self) -> &'static str {
        match self {
            ChannelKind::Transitions => "keyexprs::TransitionBatch",
            ChannelKind::Policy | ChannelKind::PolicyJson => "keyexprs::Policy",
            ChannelKind::Stats => "keyexprs::Stats",
        }
    }

    /// The schema encoding (`jsonschema` for the JSON channels).
    pub fn schema_encoding(self) -> &'static str {
        match self {
            ChannelKind::Transitions | ChannelKind::Policy => POSTCARD_LAYOUT,
            ChannelKind::PolicyJson | ChannelKind::Stats => "jsonschema",
        }
    }

    /// The message encoding.
    pub fn message_encoding(self) -> &'static str {
        match self {
            ChannelKind::Transitions | ChannelKind::Policy => POSTCARD,
            ChannelKind::PolicyJson | ChannelKind::Stats => "json",
        }
    }

    /// The Zenoh encoding the payload was published with (kept as channel metadata).
    pub fn zenoh_encoding(self) -> &'static str {
        match self {
            ChannelKind::Transitions => <keyexprs::TransitionBatch as WireMessage>::ENCODING,
            ChannelKind::Policy => <keyexprs::Policy as WireMessage>::ENCODING,
            ChannelKind::PolicyJson => keyexprs::POLICY_JSON_ENCODING,
            ChannelKind::Stats => keyexprs::STATS_ENCODING,
        }
    }

    /// The schema's data.
    pub fn schema_data(self) -> Vec<u8> {
        let postcard = |ty: &str| {
            format!(
                "{ty}, wire schema version {SCHEMA_VERSION} (its first field, a postcard \
                 varint), postcard-encoded exactly as published on Zenoh; the layout is in \
                 keyexprs/README.md and keyexprs/src"
            )
        };
        match self {
            ChannelKind::Transitions => postcard("keyexprs::TransitionBatch").into_bytes(),
            ChannelKind::Policy => postcard("keyexprs::Policy").into_bytes(),
            ChannelKind::PolicyJson => serde_json::json!({
                "title": self.schema_name(),
                "description": "A policy of the learner: one greedy action, value, known-ness \
                                and type per state",
                "type": "object",
                "properties": {
                    "schema_version": {"type": "integer"},
                    "fleet": {"type": "string"},
                    "env_hash": {"type": "integer"},
                    "version": {"type": "integer"},
                    "agent": {"type": "string"},
                    "actions": {"type": "array", "items": {"type": "integer"}},
                    "values": {"type": "array", "items": {"type": "number"}},
                    "knownness": {"type": "array", "items": {"type": "number"}},
                    "types": {"type": "array", "items": {"type": "integer"}},
                    "n_types": {"type": "integer"},
                    "sim_transitions": {"type": "integer"},
                    "real_transitions": {"type": "integer"},
                    "issued_at_unix_ms": {"type": "integer"}
                },
                "required": ["schema_version", "fleet", "env_hash", "version", "actions"]
            })
            .to_string()
            .into_bytes(),
            ChannelKind::Stats => serde_json::json!({
                "title": self.schema_name(),
                "description": "A node's stats as published on stats/<role>/<id>: \
                                keyexprs::LearnerStats, WorkerStats or BridgeStats by role",
                "type": "object"
            })
            .to_string()
            .into_bytes(),
        }
    }

    /// The kind of a channel with this schema name and message encoding. `Err(version)`: a
    /// snake-rl wire schema of another version; `Ok(None)`: not a snake-rl channel.
    fn of(schema_name: &str, message_encoding: &str) -> Result<Option<ChannelKind>, u16> {
        for kind in ChannelKind::ALL {
            if kind.message_encoding() != message_encoding {
                continue;
            }
            if schema_name == kind.schema_name() {
                return Ok(Some(kind));
            }
            let versioned = matches!(kind, ChannelKind::Transitions | ChannelKind::Policy);
            if let Some(v) = schema_name
                .strip_prefix(kind.type_name())
                .and_then(|rest| rest.strip_prefix("@v"))
                .filter(|_| versioned)
            {
                return Err(v.parse().unwrap_or(0));
            }
        }
        Ok(None)
    }
}

/// What a recording is of: the `snake-rl` metadata record.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordingMeta {
    /// The fleet recorded.
    pub fleet: String,
    /// The environment the fleet runs.
    pub env: EnvKind,
    /// The grid's layout seed (`--layout-seed`).
    pub layout_seed: u64,
    /// The snake's whole sim config as JSON (`None` on the grid).
    pub sim_config: Option<String>,
    /// The env-spec hash of that environment.
    pub env_hash: u64,
    /// The wire schema version of the postcard channels.
    pub schema_version: u16,
    /// The program that wrote it (`snakectl 0.1.0`).
    pub writer: String,
    /// Wall-clock start, ms since the Unix epoch.
    pub started_unix_ms: u64,
}

impl RecordingMeta {
    /// The metadata of a recording of `fleet` running the environment of `env`.
    pub fn new(fleet: &str, env: &EnvArgs, started_unix_ms: u64) -> anyhow::Result<Self> {
        let sim_config = match env.env {
            EnvKind::Grid => None,
            EnvKind::Snake => Some(serde_json::to_string(&SimConfig::load_or_default(
                env.sim_config.as_deref(),
            )?)?),
        };
        let mut meta = RecordingMeta {
            fleet: fleet.to_owned(),
            env: env.env,
            layout_seed: env.layout_seed,
            sim_config,
            env_hash: 0,
            schema_version: SCHEMA_VERSION,
            writer: format!("snakectl {}", env!("CARGO_PKG_VERSION")),
            started_unix_ms,
        };
        meta.env_hash = meta.computed_spec()?.fingerprint();
        anyhow::ensure!(
            meta.env_hash == env.spec()?.fingerprint(),
            "the sim config's task gives another env hash than --env {}",
            env.env.name()
        );
        Ok(meta)
    }

    /// The snake's sim config (`None` on the grid).
    pub fn sim_config(&self) -> anyhow::Result<Option<SimConfig>> {
        Ok(match &self.sim_config {
            Some(text) => Some(SimConfig::from_json(text)?),
            None => None,
        })
    }

    /// The environment spec the metadata describes, as this build computes it.
    fn computed_spec(&self) -> anyhow::Result<EnvSpec> {
        Ok(match self.sim_config()? {
            Some(cfg) => cfg.task().spec(),
            None => EnvArgs {
                env: self.env,
                layout_seed: self.layout_seed,
                sim_config: None,
            }
            .spec()?,
        })
    }

    /// The environment spec, checked against the recorded env hash.
    pub fn spec(&self, path: &std::path::Path) -> Result<EnvSpec, RecordingError> {
        let spec = self
            .computed_spec()
            .map_err(|e| RecordingError::BadMetadata {
                path: path.to_owned(),
                reason: format!("its environment does not load: {e:#}"),
            })?;
        if spec.fingerprint() != self.env_hash {
            return Err(RecordingError::EnvMismatch {
                path: path.to_owned(),
                env: format!("{} {}", self.env.name(), spec.name),
                recorded: self.env_hash,
                computed: spec.fingerprint(),
            });
        }
        Ok(spec)
    }

    /// As the metadata record's string map.
    fn to_map(&self) -> BTreeMap<String, String> {
        let mut m = BTreeMap::from([
            ("fleet".to_owned(), self.fleet.clone()),
            ("env".to_owned(), self.env.name().to_owned()),
            ("layout_seed".to_owned(), self.layout_seed.to_string()),
            ("env_hash".to_owned(), format!("{:#018x}", self.env_hash)),
            ("schema_version".to_owned(), self.schema_version.to_string()),
            ("writer".to_owned(), self.writer.clone()),
            (
                "started_unix_ms".to_owned(),
                self.started_unix_ms.to_string(),
            ),
        ]);
        if let Some(c) = &self.sim_config {
            m.insert("sim_config".to_owned(), c.clone());
        }
        m
    }

    /// Reads the metadata record's string map back.
    fn from_map(m: &BTreeMap<String, String>) -> Result<Self, String> {
        let get = |k: &str| m.get(k).ok_or_else(|| format!("metadata has no {k:?}"));
        let num = |k: &str| -> Result<u64, String> {
            get(k)?
                .parse()
                .map_err(|e| format!("metadata {k:?} is not a number: {e}"))
        };
        let env = match get("env")?.as_str() {
            "grid" => EnvKind::Grid,
            "snake" => EnvKind::Snake,
            other => return Err(format!("metadata env {other:?} is neither grid nor snake")),
        };
        let hash = get("env_hash")?;
        let env_hash = u64::from_str_radix(hash.trim_start_matches("0x"), 16)
            .map_err(|e| format!("metadata env_hash {hash:?}: {e}"))?;
        let schema_version = u16::try_from(num("schema_version")?)
            .map_err(|_| "metadata schema_version is out of range".to_owned())?;
        let sim_config = m.get("sim_config").cloned();
        if env == EnvKind::Snake && sim_config.is_none() {
            return Err("a snake recording's metadata has no sim_config".to_owned());
        }
        Ok(RecordingMeta {
            fleet: get("fleet")?.clone(),
            env,
            layout_seed: num("layout_seed")?,
            sim_config,
            env_hash,
            schema_version,
            writer: get("writer")?.clone(),
            started_unix_ms: num("started_unix_ms")?,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn metadata_round_trips_and_rebuilds_the_env() {
        for env in [
            EnvArgs::default(),
            EnvArgs {
                env: EnvKind::Snake,
                ..EnvArgs::default()
            },
        ] {
            let meta = RecordingMeta::new("f", &env, 7).unwrap();
            let back = RecordingMeta::from_map(&meta.to_map()).unwrap();
            assert_eq!(back, meta);
            let spec = back.spec(std::path::Path::new("x")).unwrap();
            assert_eq!(spec.fingerprint(), env.spec().unwrap().fingerprint());
        }
    }

    #[test]
    fn schema_names_carry_the_version() {
        let t = ChannelKind::Transitions;
        assert_eq!(
            ChannelKind::of(&t.schema_name(), POSTCARD),
            Ok(Some(ChannelKind::Transitions))
        );
        assert_eq!(
            ChannelKind::of("keyexprs::TransitionBatch@v3", POSTCARD),
            Err(3)
        );
        assert_eq!(ChannelKind::of("foxglove.Log", "json"), Ok(None));
        assert_eq!(
            ChannelKind::of(&ChannelKind::Policy.schema_name(), "json"),
            Ok(Some(ChannelKind::PolicyJson))
        );
    }
}
