//! The learner's checkpoint: the ingest state (both count tables, the de-duplication
//! ledgers, the counters), the last published policy version and the agent, with what they
//! belong to (fleet, env-spec hash, agent configuration).
//!
//! **File.** `SNKC` | format (u32 LE) | CRC-32 of the body (u32 LE) | body (postcard). The
//! format is read first, so a checkpoint of another layout is named as such; the CRC catches
//! a damaged body before it is decoded; on load the state's invariants are checked
//! ([`IngestState::check`]). Written atomically (a temp file beside it, fsync, rename, fsync
//! of the directory).
//!
//! **Generations.** Each save keeps the one before as `<file>.prev`. A newest checkpoint
//! that is missing (a crash between the two renames), damaged or breaks an invariant is
//! reported, naming the file, and the previous generation is loaded instead. A checkpoint of
//! another format is refused outright: it is not damaged, and an older generation would
//! silently roll the learner back.
//!
//! **Snapshots and the log.** A checkpoint is a snapshot; what the learner folds after it
//! goes to the ingest log ([`log`]), and [`StateStore`] decides at each round of
//! acknowledgements whether to append to the log or write a new snapshot.

use crate::ingest::IngestState;
use agents::learners::AnyLearner;
use agents::model::RamSpec;
use anyhow::Context;
use atomic_write_file::AtomicWriteFile;
use serde::{Deserialize, Serialize};
use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};

/// Bumped whenever the layout below changes (2: the SC-Rmax learners carry their
/// exploration, type evidence, bonus table and held identifications; 3: count tables carry
/// displacement moments, SC-Rmax its sites, frames and relocation laws; 4: the rejection
/// counters carry `key_mismatch`; 5: magic, CRC and the agent configuration; 6: bounded
/// worker books, with retired runs and the `worker_cap` and `run_cap` counters; and the
/// learner's epoch; 7: SC-Rmax's neighbour coupling, Eq. S, and its sites' neighbours; 8:
/// the CRP learner holds an SC-Rmax fit at the CRP's `K`; 9: the exploration carries the
/// coherence probe, Eq. B3).
pub const CHECKPOINT_FORMAT: u32 = 9;
/// The first bytes of a checkpoint file.
const MAGIC: &[u8; 4] = b"SNKC";
/// Magic, format and CRC.
const HEADER: usize = 12;

/// What shapes the agent's state: a checkpoint written under one configuration is refused
/// under another (`learner` flags `--agent`, `--clusters`, `--m`, `--exploration`,
/// `--agent-seed`, `--real-weight`, `--sim-prior-strength`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AgentConfig {
    /// The agent's name (`sc_rmax`, `sc_rmax_auto`, `rmax`, `oracle`).
    pub agent: String,
    /// SC-Rmax's number of types (1 for the others and for `auto`).
    pub n_types: usize,
    /// The known-ness threshold m.
    pub m: f64,
    /// SC-Rmax's exploration.
    pub exploration: String,
    /// The agent's seed.
    pub seed: u64,
    /// The weight of one real transition.
    pub real_weight: f64,
    /// The sim prior's strength c.
    pub sim_prior_strength: f64,
}

impl AgentConfig {
    /// `Ok` if `self` (the learner's) may resume a checkpoint made under `theirs`; otherwise
    /// a message naming each difference.
    pub fn admits(&self, theirs: &AgentConfig) -> Result<(), String> {
        let mut diffs = Vec::new();
        let mut field = |name: &str, ours: String, them: String| {
            if ours != them {
                diffs.push(format!("{name}: checkpoint {them}, this learner {ours}"));
            }
        };
        field("agent", self.agent.clone(), theirs.agent.clone());
        field(
            "types",
            self.n_types.to_string(),
            theirs.n_types.to_string(),
        );
        field("m", self.m.to_string(), theirs.m.to_string());
        field(
            "exploration",
            self.exploration.clone(),
            theirs.exploration.clone(),
        );
        field("agent seed", self.seed.to_string(), theirs.seed.to_string());
        field(
            "real weight",
            self.real_weight.to_string(),
            theirs.real_weight.to_string(),
        );
        field(
            "sim prior strength",
            self.sim_prior_strength.to_string(),
            theirs.sim_prior_strength.to_string(),
        );
        match diffs.is_empty() {
            true => Ok(()),
            false => Err(diffs.join("; ")),
        }
    }
}

/// What a restarted learner resumes from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Checkpoint {
    /// The fleet it belongs to.
    pub fleet: String,
    /// The env-spec hash of the model.
    pub env_hash: u64,
    /// The agent configuration that made `agent`; `None` for counts alone (a checkpoint
    /// that `snakectl replay` wrote), which any agent may resume.
    pub agent_config: Option<AgentConfig>,
    /// The learner's epoch ([`keyexprs::new_epoch`]): drawn by a learner that starts without
    /// a checkpoint, kept by every one that resumes from this.
    pub epoch: u64,
    /// The generation of the ingest log that follows this snapshot ([`log`]).
    pub log_generation: u64,
    /// The last published policy version: the next one is `version + 1`.
    pub version: u64,
    /// The counts and ledgers.
    pub ingest: IngestState,
    /// The agent as of the last published policy, if one was.
    pub agent: Option<AnyLearner>,
}

/// Why one checkpoint file could not be used.
#[derive(Debug)]
enum Unusable {
    /// Another format: refused, no fallback.
    Foreign(String),
    /// Damaged or inconsistent: the previous generation is tried.
    Damaged(String),
}

/// The previous generation of the checkpoint at `path`: `<path>.prev`.
pub fn previous_generation(path: &Path) -> PathBuf {
    let mut p = path.as_os_str().to_owned();
    p.push(".prev");
    PathBuf::from(p)
}

/// The lock `<path>.lock` that one learner holds on the checkpoint at `path` while it runs
/// (an advisory `flock`, released when the process ends however it ends).
#[derive(Debug)]
pub struct CheckpointLock {
    _file: fs::File,
}

impl CheckpointLock {
    /// Takes the lock, creating the checkpoint's directory; refused, naming the holder's pid,
    /// while another learner holds it.
    pub fn take(path: &Path) -> anyhow::Result<CheckpointLock> {
        let mut lock_path = path.as_os_str().to_owned();
        lock_path.push(".lock");
        let lock_path = PathBuf::from(lock_path);
        if let Some(dir) = lock_path.parent().filter(|d| !d.as_os_str().is_empty()) {
            fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        }
        let mut file = fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&lock_path)
            .with_context(|| format!("opening {}", lock_path.display()))?;
        match file.try_lock() {
            Ok(()) => {}
            Err(fs::TryLockError::WouldBlock) => {
                let holder = fs::read_to_string(&lock_path).unwrap_or_default();
                anyhow::bail!(
                    "{} is held by another learner (pid {}): give this one its own --state-dir, \
                     or --ephemeral",
                    lock_path.display(),
                    holder.trim()
                );
            }
            Err(fs::TryLockError::Error(e)) => {
                return Err(e).with_context(|| format!("locking {}", lock_path.display()))
            }
        }
        file.set_len(0)?;
        write!(file, "{}", std::process::id())?;
        Ok(CheckpointLock { _file: file })
    }
}

impl Checkpoint {
    /// Writes the checkpoint atomically to `path`; what was there becomes
    /// [`previous_generation`]. Returns the bytes written.
    pub fn save(&self, path: &Path) -> anyhow::Result<u64> {
        let body = postcard::to_allocvec(self)?;
        let mut bytes = Vec::with_capacity(HEADER + body.len());
        bytes.extend_from_slice(MAGIC);
        bytes.extend_from_slice(&CHECKPOINT_FORMAT.to_le_bytes());
        bytes.extend_from_slice(&crc32fast::hash(&body).to_le_bytes());
        bytes.extend_from_slice(&body);
        let mut f = AtomicWriteFile::open(path)?;
        f.write_all(&bytes)?;
        match fs::rename(path, previous_generation(path)) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => return Err(e.into()),
        }
        // The commit renames the new file into place and fsyncs the directory (both renames).
        f.commit()?;
        Ok(bytes.len() as u64)
    }

    /// The durable state at `path`: the newest usable snapshot ([`Checkpoint::load`]) with
    /// the ingest logs after it replayed into its counts and policy version. `None` when
    /// there is no snapshot.
    pub fn load_durable(path: &Path, spec: RamSpec) -> anyhow::Result<Option<Checkpoint>> {
        let Some(mut c) = Checkpoint::load(path, spec)? else {
            return Ok(None);
        };
        let cfg = crate::IngestConfig {
            fleet: c.fleet.clone(),
            env_hash: c.env_hash,
            spec,
        };
        let mut ing = crate::Ingestor::resume(
            cfg,
            std::mem::replace(&mut c.ingest, IngestState::new(spec)),
        )?;
        let mut refused = 0u64;
        let stats = log::replay(path, c.log_generation, |record| match record {
            log::LogRecord::Batch { key, payload } => {
                if !matches!(
                    ing.ingest(&key, &payload),
                    Ok(crate::IngestOutcome::Folded { .. })
                ) {
                    refused += 1;
                }
            }
            log::LogRecord::Version(v) => c.version = c.version.max(v),
        })
        .with_context(|| format!("replaying the ingest log of {}", path.display()))?;
        if stats.records > 0 {
            tracing::info!(
                records = stats.records,
                refused,
                version = c.version,
                "replayed the ingest log of {}",
                path.display()
            );
        }
        c.ingest = ing.state().clone();
        Ok(Some(c))
    }

    /// Moves a damaged newest snapshot at `path` aside to `<path>.corrupt`, kept for a
    /// post-mortem, so that the next save keeps the usable previous generation as `.prev`
    /// (rotating the damaged file into `.prev` would leave no usable fallback). For a
    /// learner that resumed from the previous generation, before it writes again.
    pub fn set_aside_damaged(path: &Path, spec: RamSpec) -> anyhow::Result<()> {
        if let Err(Unusable::Damaged(why)) = read(path, spec) {
            let mut to = path.as_os_str().to_owned();
            to.push(".corrupt");
            fs::rename(path, &to).with_context(|| {
                format!("moving the damaged checkpoint {} aside", path.display())
            })?;
            tracing::warn!("{why}: kept as {}", PathBuf::from(to).display());
        }
        Ok(())
    }

    /// Reads the checkpoint at `path` for a learner of `spec`, falling back to the previous
    /// generation when the newest is missing or damaged; `None` when there is neither.
    pub fn load(path: &Path, spec: RamSpec) -> anyhow::Result<Option<Checkpoint>> {
        let prev = previous_generation(path);
        let newest = match read(path, spec) {
            Ok(Some(c)) => return Ok(Some(c)),
            Err(Unusable::Foreign(why)) => anyhow::bail!("{why}"),
            Ok(None) => None,
            Err(Unusable::Damaged(why)) => Some(why),
        };
        match (read(&prev, spec), newest) {
            (Ok(None), None) => Ok(None),
            (Ok(Some(c)), why) => {
                tracing::error!(
                    "{}; resuming from the previous generation {} (version {})",
                    why.unwrap_or_else(|| format!("checkpoint {} missing", path.display())),
                    prev.display(),
                    c.version
                );
                Ok(Some(c))
            }
            (Ok(None), Some(why)) => {
                anyhow::bail!(
                    "{why}, and there is no previous generation {}",
                    prev.display()
                )
            }
            (Err(Unusable::Foreign(p) | Unusable::Damaged(p)), why) => anyhow::bail!(
                "{}, and the previous generation is unusable too: {p}",
                why.unwrap_or_else(|| format!("checkpoint {} missing", path.display()))
            ),
        }
    }
}

/// Reads one checkpoint file: `Ok(None)` if there is none.
fn read(path: &Path, spec: RamSpec) -> Result<Option<Checkpoint>, Unusable> {
    let damaged = |why: String| Unusable::Damaged(format!("checkpoint {} {why}", path.display()));
    let bytes = match fs::read(path) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(damaged(format!("cannot be read: {e}"))),
    };
    if bytes.len() < HEADER || &bytes[..4] != MAGIC {
        return Err(damaged(
            "is not a learner checkpoint (no SNKC header)".into(),
        ));
    }
    let word = |i: usize| u32::from_le_bytes([bytes[i], bytes[i + 1], bytes[i + 2], bytes[i + 3]]);
    let format = word(4);
    if format != CHECKPOINT_FORMAT {
        return Err(Unusable::Foreign(format!(
            "checkpoint {} has format {format}, this learner reads {CHECKPOINT_FORMAT}: start \
             from a fresh --checkpoint path (or the learner version that wrote it)",
            path.display()
        )));
    }
    let body = &bytes[HEADER..];
    if crc32fast::hash(body) != word(8) {
        return Err(damaged("is damaged (CRC mismatch)".into()));
    }
    let c: Checkpoint =
        postcard::from_bytes(body).map_err(|e| damaged(format!("does not decode: {e}")))?;
    c.ingest
        .check(spec)
        .map_err(|e| damaged(format!("is inconsistent: {e}")))?;
    Ok(Some(c))
}

pub mod log;
#[cfg(test)]
mod log_tests;
mod store;
#[cfg(test)]
mod tests;

pub use store::StateStore;
