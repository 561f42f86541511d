//! The learner's checkpoint: the ingest state (both count tables, the de-duplication
//! ledgers, the counters), the last published policy version and the agent. Written
//! atomically: a temp file beside the target, fsync, rename, fsync of the directory.

use crate::ingest::IngestState;
use agents::learners::AnyLearner;
use atomic_write_file::AtomicWriteFile;
use serde::{Deserialize, Serialize};
use std::fs;
use std::io::Write;
use std::path::Path;

/// Bumped whenever the layout below changes (2: the SC-Rmax learners carry their
/// exploration, type evidence, bonus table and held identifications; 3: count tables carry
/// displacement moments, SC-Rmax its sites, frames and relocation laws; 4: the rejection
/// counters carry `key_mismatch`).
pub const CHECKPOINT_FORMAT: u32 = 4;

/// What a restarted learner resumes from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Checkpoint {
    /// [`CHECKPOINT_FORMAT`].
    pub format: u32,
    /// The fleet it belongs to.
    pub fleet: String,
    /// The env-spec hash of the model.
    pub env_hash: u64,
    /// The last published policy version: the next one is `version + 1`.
    pub version: u64,
    /// The counts and ledgers.
    pub ingest: IngestState,
    /// The agent as of the last published policy, if one was.
    pub agent: Option<AnyLearner>,
}

impl Checkpoint {
    /// Writes the checkpoint atomically to `path`.
    pub fn save(&self, path: &Path) -> anyhow::Result<()> {
        let bytes = postcard::to_allocvec(self)?;
        // A temp file beside `path`, fsynced, renamed over it, the directory fsynced.
        let mut f = AtomicWriteFile::open(path)?;
        f.write_all(&bytes)?;
        f.commit()?;
        Ok(())
    }

    /// Reads a checkpoint, or `None` when there is no file at `path`.
    pub fn load(path: &Path) -> anyhow::Result<Option<Checkpoint>> {
        let bytes = match fs::read(path) {
            Ok(b) => b,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(e.into()),
        };
        // The format is the first field: read it alone, so a checkpoint of another layout
        // is named as such instead of failing to decode.
        let unreadable = |e| anyhow::anyhow!("checkpoint {} unreadable: {e}", path.display());
        let (format, _) = postcard::take_from_bytes::<u32>(&bytes).map_err(unreadable)?;
        anyhow::ensure!(
            format == CHECKPOINT_FORMAT,
            "checkpoint {} has format {format}, this learner reads {CHECKPOINT_FORMAT}",
            path.display(),
        );
        Ok(Some(postcard::from_bytes(&bytes).map_err(unreadable)?))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use agents::model::RamSpec;

    #[test]
    fn save_then_load_round_trips_and_leaves_no_temp() {
        let dir = std::env::temp_dir().join(format!("ckpt-test-{}", std::process::id()));
        fs::create_dir_all(&dir).unwrap();
        let path = dir.join("learner.ckpt");
        assert!(Checkpoint::load(&path).unwrap().is_none());
        let c = Checkpoint {
            format: CHECKPOINT_FORMAT,
            fleet: "f".into(),
            env_hash: 3,
            version: 17,
            ingest: IngestState::new(RamSpec {
                n_states: 2,
                n_actions: 2,
                n_outcomes: 2,
            }),
            agent: None,
        };
        c.save(&path).unwrap();
        c.save(&path).unwrap();
        assert_eq!(Checkpoint::load(&path).unwrap(), Some(c));
        assert!(!path.with_extension("tmp").exists());
        fs::write(&path, b"junk").unwrap();
        assert!(Checkpoint::load(&path).is_err());
        // An older layout is named by its format, even though the rest no longer decodes.
        let mut old = postcard::to_allocvec(&(CHECKPOINT_FORMAT - 1)).unwrap();
        old.extend_from_slice(b"an older layout");
        fs::write(&path, old).unwrap();
        let err = Checkpoint::load(&path).unwrap_err().to_string();
        assert!(
            err.contains(&format!("has format {}", CHECKPOINT_FORMAT - 1)),
            "{err}"
        );
        fs::remove_dir_all(&dir).unwrap();
    }
}
