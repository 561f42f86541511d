//! What the ingestor knows, checkpointed whole: the count tables, the counters, and per
//! worker the de-duplication ledgers of its runs and its policy lag; and the reports drawn
//! from the ledgers (acknowledgements, transitions per worker, lag).

use super::book::WorkerBook;
use agents::model::{CountTable, RamSpec};
use keyexprs::{Ack, RejectCounts, Source, WorkerLag, SCHEMA_VERSION};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;

/// Who acknowledges: the learner's node id, its epoch, and whether what it acknowledges is
/// in its checkpoint on disk ([`Ack::durable`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct AckOrigin {
    /// The learner's node id.
    pub learner_id: String,
    /// Its epoch ([`keyexprs::new_epoch`]).
    pub epoch: u64,
    /// Whether it checkpoints before it acknowledges.
    pub durable: bool,
}

/// Sim worker ids the learner keeps books for. The learner cannot see Zenoh principals; the
/// router's ACL binds each principal to its own `transitions/<sim|real>/<id>` key, so the
/// learner bounds worker ids per key class, and a flood on sim keys never crowds out a robot.
pub const MAX_SIM_WORKERS: usize = 1024;
/// Robot bridges (real-source worker ids) the learner keeps books for.
pub const MAX_REAL_WORKERS: usize = 16;

/// The bound on worker ids speaking as `source`.
pub(super) fn max_workers(source: Source) -> usize {
    match source {
        Source::Sim => MAX_SIM_WORKERS,
        Source::Real => MAX_REAL_WORKERS,
    }
}

/// Everything the ingestor knows: checkpointed whole.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct IngestState {
    /// Sim counts.
    pub sim: CountTable,
    /// Real counts.
    pub real: CountTable,
    /// Sim transitions folded.
    pub sim_transitions: u64,
    /// Real transitions folded.
    pub real_transitions: u64,
    /// Batches folded.
    pub batches: u64,
    /// Duplicates dropped.
    pub duplicates: u64,
    /// Rejections by kind.
    pub rejected: RejectCounts,
    /// Runs retired (shrunk to their settled mark) to keep a worker within its open runs.
    pub retired_runs: u64,
    /// Retired runs forgotten past the bound a worker may hold.
    pub forgotten_runs: u64,
    pub(super) workers: HashMap<String, WorkerBook>,
}

impl IngestState {
    /// An empty state for `spec`.
    pub fn new(spec: RamSpec) -> Self {
        IngestState {
            sim: CountTable::new(spec),
            real: CountTable::new(spec),
            sim_transitions: 0,
            real_transitions: 0,
            batches: 0,
            duplicates: 0,
            rejected: RejectCounts::default(),
            retired_runs: 0,
            forgotten_runs: 0,
            workers: HashMap::new(),
        }
    }

    /// Checks a state read from a checkpoint against the learner's `spec`: both tables of
    /// that shape with finite, non-negative counts, every ledger within its bounds, and the
    /// ledgers' transitions adding up to the folded ones. Says what is wrong.
    pub fn check(&self, spec: RamSpec) -> Result<(), String> {
        for (name, table) in [("sim", &self.sim), ("real", &self.real)] {
            spec.check_same(table.spec())
                .and_then(|()| table.check())
                .map_err(|e| format!("the {name} count table: {e}"))?;
        }
        let mut in_ledgers = 0u64;
        for source in [Source::Sim, Source::Real] {
            let n = self.workers_of(source);
            if n > max_workers(source) {
                return Err(format!(
                    "{n} {} workers, past the bound {}",
                    source.as_str(),
                    max_workers(source)
                ));
            }
        }
        for book in self.workers.values() {
            in_ledgers = in_ledgers
                .checked_add(book.check()?)
                .ok_or("the ledgers' transitions overflow")?;
        }
        let folded = self.sim_transitions.checked_add(self.real_transitions);
        if folded != Some(in_ledgers) {
            return Err(format!(
                "the ledgers hold {in_ledgers} transitions, the counters {} sim + {} real",
                self.sim_transitions, self.real_transitions
            ));
        }
        Ok(())
    }

    /// Workers speaking as `source`.
    pub(super) fn workers_of(&self, source: Source) -> usize {
        self.workers.values().filter(|b| b.source == source).count()
    }

    /// The acknowledgements due since the last call (one per worker with new batches).
    pub(super) fn take_acks(&mut self, fleet: &str, origin: &AckOrigin) -> Vec<Ack> {
        self.workers
            .iter_mut()
            .filter(|(_, b)| b.ack_due)
            .map(|(id, b)| Ack {
                schema_version: SCHEMA_VERSION,
                fleet: fleet.to_owned(),
                worker_id: id.clone(),
                learner_id: origin.learner_id.clone(),
                epoch: origin.epoch,
                durable: origin.durable,
                runs: b.take_run_acks(),
            })
            .collect()
    }

    /// Transitions folded per worker (over all its runs), sorted by worker id.
    pub(super) fn worker_transitions(&self) -> Vec<(String, u64)> {
        let mut out: Vec<(String, u64)> = self
            .workers
            .iter()
            .map(|(id, b)| (id.clone(), b.transitions()))
            .collect();
        out.sort();
        out
    }

    /// Per-worker policy lag, sorted by worker id.
    pub(super) fn lag(&self) -> Vec<WorkerLag> {
        let mut out: Vec<WorkerLag> = self
            .workers
            .iter()
            .map(|(id, b)| WorkerLag {
                worker_id: id.clone(),
                batches: b.lag.batches,
                min: b.lag.min,
                mean: if b.lag.batches == 0 {
                    0.0
                } else {
                    b.lag.sum as f64 / b.lag.batches as f64
                },
                max: b.lag.max,
            })
            .collect();
        out.sort_by(|a, b| a.worker_id.cmp(&b.worker_id));
        out
    }
}
