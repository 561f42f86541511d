//! The e-stop latch: a file under the bridge's state directory that holds an engaged e-stop
//! across process restarts. Every e-stop (the `cmd/estop` key, SIGUSR1, the e-stop file) is
//! written here, fsynced, *before* the loop is told to vent; a bridge that starts with the
//! latch set stays stopped. Only an explicit release (`snakectl estop release`, or SIGUSR2
//! on the robot) removes it. A latch file that cannot be read still counts as set: in doubt,
//! the robot stays vented.

use crate::durable::{parent_dir, remove_durably};
use atomic_write_file::AtomicWriteFile;
use keyexprs::unix_ms;
use serde::{Deserialize, Serialize};
use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};

/// What the latch file records of the e-stop that set it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct LatchRecord {
    /// When it was engaged, milliseconds since the Unix epoch.
    pub engaged_at_unix_ms: u64,
    /// What engaged it: `key`, `signal` or `file`.
    pub source: String,
    /// Who engaged it, as the e-stop message says (`key`), or the local source.
    pub by: String,
    /// The reason given.
    pub reason: String,
}

impl LatchRecord {
    /// A record of an e-stop engaged now.
    pub fn now(source: &str, by: &str, reason: &str) -> LatchRecord {
        LatchRecord {
            engaged_at_unix_ms: unix_ms(),
            source: source.to_owned(),
            by: by.to_owned(),
            reason: reason.to_owned(),
        }
    }
}

/// The latch file of one bridge.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct EStopLatch {
    path: PathBuf,
}

impl EStopLatch {
    /// The latch at `path` (its directory is created when the latch is first set).
    pub fn new(path: PathBuf) -> EStopLatch {
        EStopLatch { path }
    }

    /// Where it is.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Whether it is set, and what set it (`None` inside: set, but unreadable).
    pub fn read(&self) -> Option<Option<LatchRecord>> {
        if keyexprs::fault_armed!("estop_latch_ignored") {
            return None;
        }
        match fs::read(&self.path) {
            Ok(bytes) => Some(serde_json::from_slice(&bytes).ok()),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => None,
            // Unreadable for another reason (permissions, I/O): in doubt, set.
            Err(_) => Some(None),
        }
    }

    /// Sets it durably: the record is written to a temp file, fsynced, renamed over the
    /// latch, and the directory fsynced.
    pub fn set(&self, record: &LatchRecord) -> std::io::Result<()> {
        fs::create_dir_all(parent_dir(&self.path))?;
        let mut f = AtomicWriteFile::open(&self.path)?;
        f.write_all(&serde_json::to_vec(record)?)?;
        f.commit()
    }

    /// Clears it durably (the file removed, the directory fsynced).
    pub fn clear(&self) -> std::io::Result<()> {
        remove_durably(&self.path)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn set_survives_a_new_handle_and_clear_removes_it() {
        let dir = std::env::temp_dir().join(format!("latch-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        let latch = EStopLatch::new(dir.join("state/estop.latch"));
        assert_eq!(latch.read(), None);
        let r = LatchRecord::now("key", "alice", "hand in the arena");
        latch.set(&r).unwrap();
        assert_eq!(
            EStopLatch::new(latch.path().to_owned()).read(),
            Some(Some(r))
        );
        // An unreadable latch is still a latch.
        fs::write(latch.path(), b"{ torn").unwrap();
        assert_eq!(latch.read(), Some(None));
        latch.clear().unwrap();
        assert_eq!(latch.read(), None);
        latch.clear().unwrap();
        fs::remove_dir_all(&dir).unwrap();
    }
}
