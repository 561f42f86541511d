//! Which acknowledgements may delete journal records: only a *durable* one (the learner holds
//! the batches in its checkpoint on disk) from the *trusted learner* (the journal config's
//! `trusted_learner`, a node id) of its *newest epoch*.
//!
//! A learner draws an epoch when it starts without a checkpoint and keeps it in its
//! checkpoint; epochs order by creation ([`keyexprs::new_epoch`]). A durable ack of a newer
//! epoch means the learner lost or replaced its state: the bridge adopts the new epoch
//! (logged and counted; what the old one acknowledged stays settled) and writes it to
//! `learner.json` beside the segments, so a restarted bridge still refuses the old one. An
//! ack of an older epoch comes from a stale learner process and deletes nothing. Acks that
//! delete nothing are counted; the records stay and are resent until a trusted ack comes.

use crate::durable::parent_dir;
use atomic_write_file::AtomicWriteFile;
use keyexprs::Ack;
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::{Path, PathBuf};

/// The trusted epoch's file name in the journal directory.
pub const TRUST_FILE: &str = "learner.json";

/// The default trusted learner: the learner's default node id.
pub const DEFAULT_TRUSTED_LEARNER: &str = "learner";

/// What the bridge makes of one acknowledgement.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AckVerdict {
    /// Durable, from the trusted learner's newest epoch: it may delete records.
    Trusted,
    /// From an `--ephemeral` learner: what it holds dies with it.
    NotDurable,
    /// From another learner than the trusted one.
    OtherLearner,
    /// From an epoch older than the trusted one.
    StaleEpoch,
}

/// The trusted learner and its newest epoch seen.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub(super) struct LearnerTrust {
    learner_id: String,
    epoch: Option<u64>,
    #[serde(skip)]
    path: PathBuf,
}

impl LearnerTrust {
    /// The trust of the journal in `dir` in `learner_id`: its epoch from `learner.json` if
    /// that names the same learner (a file that cannot be read trusts the next epoch).
    pub(super) fn load(dir: &Path, learner_id: &str) -> LearnerTrust {
        let path = dir.join(TRUST_FILE);
        let epoch = match std::fs::read(&path) {
            Ok(bytes) => match serde_json::from_slice::<LearnerTrust>(&bytes) {
                Ok(t) if t.learner_id == learner_id => t.epoch,
                Ok(_) => None,
                Err(e) => {
                    tracing::warn!("{}: {e}; trusting the next epoch", path.display());
                    None
                }
            },
            Err(_) => None,
        };
        LearnerTrust {
            learner_id: learner_id.to_owned(),
            epoch,
            path,
        }
    }

    /// Judges `ack`, adopting (and persisting) a newer epoch of the trusted learner. `Ok`
    /// with whether the epoch changed.
    pub(super) fn judge(&mut self, ack: &Ack) -> std::io::Result<(AckVerdict, bool)> {
        if ack.learner_id != self.learner_id {
            return Ok((AckVerdict::OtherLearner, false));
        }
        if !ack.durable {
            return Ok((AckVerdict::NotDurable, false));
        }
        match self.epoch {
            Some(e) if ack.epoch == e => Ok((AckVerdict::Trusted, false)),
            Some(e) if ack.epoch < e => Ok((AckVerdict::StaleEpoch, false)),
            old => {
                if let Some(old) = old {
                    tracing::warn!(
                        "learner {:?} acknowledges from a new epoch {:#x} (was {old:#x}): it \
                         lost or replaced its checkpoint; what the old epoch acknowledged stays \
                         settled",
                        self.learner_id,
                        ack.epoch
                    );
                }
                self.epoch = Some(ack.epoch);
                self.store()?;
                Ok((AckVerdict::Trusted, old.is_some()))
            }
        }
    }

    fn store(&self) -> std::io::Result<()> {
        std::fs::create_dir_all(parent_dir(&self.path))?;
        let mut f = AtomicWriteFile::open(&self.path)?;
        f.write_all(&serde_json::to_vec(self)?)?;
        f.commit()
    }
}
