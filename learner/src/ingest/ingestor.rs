//! The per-batch path: decode, check (the header, the key it arrived on, the sequence
//! arithmetic), de-duplicate against the run's ledger, fold.

use super::book::{BookAdmission, WorkerBook, MAX_AHEAD_PER_WORKER, MAX_OPEN_RUNS};
use super::ledger::Admission;
use super::reject::{check_header, check_key, check_sequence, check_transitions, Reject};
use super::state::{max_workers, AckOrigin, IngestState};
use agents::model::{RamError, RamSpec};
use keyexprs::{decode, Ack, CodecError, Source, TransitionBatch, WorkerLag};
use serde::{Deserialize, Serialize};

/// What happened to an accepted payload.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum IngestOutcome {
    /// Folded into the counts.
    Folded {
        /// Sim or real.
        source: Source,
        /// How many transitions.
        transitions: usize,
    },
    /// Already folded before: dropped.
    Duplicate,
}

/// What the ingestor checks batches against.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct IngestConfig {
    /// The learner's fleet.
    pub fleet: String,
    /// The learner's env-spec hash.
    pub env_hash: u64,
    /// The model's sizes.
    pub spec: RamSpec,
}

/// Folds batches into an [`IngestState`].
#[derive(Debug, Clone)]
pub struct Ingestor {
    cfg: IngestConfig,
    state: IngestState,
    published_version: u64,
    /// Worker books per key class, indexed by [`Source`] (kept beside the state).
    workers: [usize; 2],
}

impl Ingestor {
    /// An ingestor with empty counts.
    pub fn new(cfg: IngestConfig) -> Self {
        let state = IngestState::new(cfg.spec);
        Ingestor {
            cfg,
            state,
            published_version: 0,
            workers: [0; 2],
        }
    }

    /// Resumes from a checkpointed state (its tables must have the config's sizes).
    pub fn resume(cfg: IngestConfig, state: IngestState) -> Result<Self, RamError> {
        cfg.spec.check_same(state.sim.spec())?;
        cfg.spec.check_same(state.real.spec())?;
        let workers = [Source::Sim, Source::Real].map(|s| state.workers_of(s));
        Ok(Ingestor {
            cfg,
            state,
            published_version: 0,
            workers,
        })
    }

    /// The counts, counters and ledgers.
    pub fn state(&self) -> &IngestState {
        &self.state
    }

    /// Tells the ingestor the latest published policy version (for the lag statistics).
    pub fn set_published_version(&mut self, v: u64) {
        self.published_version = v;
    }

    /// Decodes, checks and folds one payload that arrived on `key`. Rejections are counted
    /// here.
    pub fn ingest(&mut self, key: &str, payload: &[u8]) -> Result<IngestOutcome, Reject> {
        let out = self.try_ingest(key, payload);
        if let Err(e) = &out {
            e.count(&mut self.state.rejected);
        }
        out
    }

    fn try_ingest(&mut self, key: &str, payload: &[u8]) -> Result<IngestOutcome, Reject> {
        let batch: TransitionBatch = decode(payload).map_err(|e| match e {
            CodecError::WrongSchema { got, .. } => Reject::WrongSchema { got },
            CodecError::Malformed(m) => Reject::Malformed(m),
        })?;
        check_header(&batch, &self.cfg)?;
        check_key(&batch, key)?;
        check_sequence(&batch)?;
        let book = self.state.workers.get(batch.worker_id.as_ref());
        let admission = match book {
            Some(b) if b.source != batch.source => {
                return Err(Reject::invalid(
                    &batch,
                    format!("the worker id already speaks as {}", b.source.as_str()),
                ))
            }
            Some(b) => b.admit(batch.run_id, batch.seq, batch.low_water),
            None if self.workers[batch.source as usize] >= max_workers(batch.source) => {
                return Err(Reject::WorkerCap {
                    worker: batch.worker_id.to_string(),
                    class: batch.source.as_str(),
                    max: max_workers(batch.source),
                })
            }
            None => WorkerBook::new(batch.source).admit(batch.run_id, batch.seq, batch.low_water),
        };
        match admission {
            BookAdmission::Ledger(Admission::New) => {}
            BookAdmission::Ledger(Admission::Duplicate) if keyexprs::fault_armed!("dedup_off") => {
                // Broken on purpose: the duplicate's transitions go into the model again
                // (the ledgers and counters stay as they were).
                check_transitions(&batch, &self.cfg)?;
                let table = match batch.source {
                    Source::Sim => &mut self.state.sim,
                    Source::Real => &mut self.state.real,
                };
                for t in batch.transitions.iter() {
                    let _ = table.observe(&t, 1.0);
                }
                return Ok(IngestOutcome::Duplicate);
            }
            BookAdmission::Ledger(Admission::Duplicate) => {
                // The sender resends because it missed an ack: send it again.
                if let Some(book) = self.state.workers.get_mut(batch.worker_id.as_ref()) {
                    book.resent(batch.run_id);
                }
                self.state.duplicates += 1;
                return Ok(IngestOutcome::Duplicate);
            }
            BookAdmission::Ledger(Admission::TooFarAhead) => {
                return Err(Reject::invalid(
                    &batch,
                    format!(
                        "seq {} too far past the first unacknowledged one",
                        batch.seq
                    ),
                ))
            }
            BookAdmission::NoRoom => {
                return Err(Reject::RunCap {
                    worker: batch.worker_id.to_string(),
                    reason: format!(
                        "every one of its {MAX_OPEN_RUNS} open runs has a gap, or it holds \
                         {MAX_AHEAD_PER_WORKER} out-of-order batches"
                    ),
                })
            }
        }
        // The whole batch is checked before any of it is folded.
        check_transitions(&batch, &self.cfg)?;
        let (table, folded) = match batch.source {
            Source::Sim => (&mut self.state.sim, &mut self.state.sim_transitions),
            Source::Real => (&mut self.state.real, &mut self.state.real_transitions),
        };
        for t in batch.transitions.iter() {
            table
                .observe(&t, 1.0)
                .map_err(|e| Reject::invalid(&batch, e.to_string()))?;
        }
        let n = batch.transitions.len();
        *folded += n as u64;
        self.state.batches += 1;
        let book = match self.state.workers.get_mut(batch.worker_id.as_ref()) {
            Some(b) => b,
            None => {
                self.workers[batch.source as usize] += 1;
                self.state
                    .workers
                    .entry(batch.worker_id.to_string())
                    .or_insert_with(|| WorkerBook::new(batch.source))
            }
        };
        let kept = book.record(batch.run_id, batch.seq, batch.low_water, n as u64);
        self.state.retired_runs += kept.retired;
        self.state.forgotten_runs += kept.forgotten;
        book.lag
            .add(self.published_version.saturating_sub(batch.policy_version));
        book.ack_due = true;
        Ok(IngestOutcome::Folded {
            source: batch.source,
            transitions: n,
        })
    }

    /// The acknowledgements due since the last call (one per worker with new batches), as
    /// `origin` sends them.
    pub fn take_acks(&mut self, origin: &AckOrigin) -> Vec<Ack> {
        self.state.take_acks(&self.cfg.fleet, origin)
    }

    /// Transitions folded per worker (over all its runs), sorted by worker id.
    pub fn worker_transitions(&self) -> Vec<(String, u64)> {
        self.state.worker_transitions()
    }

    /// Per-worker policy lag, sorted by worker id.
    pub fn lag(&self) -> Vec<WorkerLag> {
        self.state.lag()
    }
}
