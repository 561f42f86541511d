//! The acknowledged watermark, `acked.json` beside the segments: for each run that still
//! has records on disk, the highest sequence number up to which the learner acknowledged
//! every batch. A segment is deleted only once all of its records are acknowledged; until
//! then the watermark tells a restarted bridge which of its records the learner already
//! holds, so they are not sent again. It extends exactly the trust that deleting a settled
//! segment already gives an acknowledgement (a learner run with `--checkpoint` acknowledges
//! only what its checkpoint holds). It is written atomically after each acknowledgement
//! that moves it, and removed when no run on disk needs it. A watermark that cannot be read
//! is ignored: every record on disk is then resent, which the learner's de-duplication
//! makes harmless.

use crate::durable::remove_durably;
use atomic_write_file::AtomicWriteFile;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, BTreeSet};
use std::io::Write;
use std::path::Path;

/// The watermark's file name in the journal directory.
pub const WATERMARK_FILE: &str = "acked.json";
/// Its format version.
const WATERMARK_FORMAT: u32 = 1;

/// Per run: the highest sequence number acknowledged with every one below it.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub(super) struct Watermark {
    format: u32,
    runs: BTreeMap<u64, u64>,
}

impl Watermark {
    /// The watermark in `dir`: empty if there is none; `Err` (with why) if it cannot be read.
    pub(super) fn load(dir: &Path) -> Result<Watermark, String> {
        let path = dir.join(WATERMARK_FILE);
        let bytes = match std::fs::read(&path) {
            Ok(b) => b,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Watermark::new()),
            Err(e) => return Err(format!("{}: {e}", path.display())),
        };
        match serde_json::from_slice::<Watermark>(&bytes) {
            Ok(w) if w.format == WATERMARK_FORMAT => Ok(w),
            Ok(w) => Err(format!(
                "{}: format {}, this bridge reads {WATERMARK_FORMAT}",
                path.display(),
                w.format
            )),
            Err(e) => Err(format!("{}: {e}", path.display())),
        }
    }

    /// An empty watermark.
    pub(super) fn new() -> Watermark {
        Watermark {
            format: WATERMARK_FORMAT,
            runs: BTreeMap::new(),
        }
    }

    /// Whether batch `seq` of `run_id` is acknowledged.
    pub(super) fn covers(&self, run_id: u64, seq: u64) -> bool {
        self.runs.get(&run_id).is_some_and(|&hc| seq <= hc)
    }

    /// Raises `run_id`'s mark to `seq`; whether it moved.
    pub(super) fn raise(&mut self, run_id: u64, seq: u64) -> bool {
        match self.runs.get(&run_id) {
            Some(&mark) if mark >= seq => false,
            _ => {
                self.runs.insert(run_id, seq);
                true
            }
        }
    }

    /// Forgets the runs without records on disk; whether any was forgotten.
    pub(super) fn keep_runs(&mut self, on_disk: &BTreeSet<u64>) -> bool {
        let before = self.runs.len();
        self.runs.retain(|run, _| on_disk.contains(run));
        self.runs.len() != before
    }

    /// Writes it to `dir` atomically (removes the file when no run needs it).
    pub(super) fn store(&self, dir: &Path) -> std::io::Result<()> {
        let path = dir.join(WATERMARK_FILE);
        if self.runs.is_empty() {
            return remove_durably(&path);
        }
        let mut f = AtomicWriteFile::open(&path)?;
        f.write_all(&serde_json::to_vec(self)?)?;
        f.commit()
    }
}
