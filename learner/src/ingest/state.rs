//! What the ingestor knows, checkpointed whole: the count tables, the counters, and per
//! worker the de-duplication ledgers of its runs and its policy lag; and the reports drawn
//! from the ledgers (acknowledgements, transitions per worker, lag).

use super::ledger::RunLedger;
use agents::model::{CountTable, RamSpec};
use keyexprs::{Ack, RejectCounts, RunAck, WorkerLag, SCHEMA_VERSION};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;

/// Per-worker bookkeeping: its runs and its policy lag.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub(super) struct WorkerBook {
    pub(super) runs: HashMap<u64, RunLedger>,
    pub(super) lag: LagStats,
    pub(super) ack_due: bool,
}

/// Running min / mean / max of `published version - acting version` over batches.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub(super) struct LagStats {
    batches: u64,
    sum: u64,
    min: u64,
    max: u64,
}

impl LagStats {
    pub(super) fn add(&mut self, lag: u64) {
        self.min = if self.batches == 0 {
            lag
        } else {
            self.min.min(lag)
        };
        self.max = self.max.max(lag);
        self.sum += lag;
        self.batches += 1;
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
        for book in self.workers.values() {
            for ledger in book.runs.values() {
                ledger.check()?;
                in_ledgers = in_ledgers
                    .checked_add(ledger.transitions())
                    .ok_or("the ledgers' transitions overflow")?;
            }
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

    /// The acknowledgements due since the last call (one per worker with new batches).
    pub(super) fn take_acks(&mut self, fleet: &str) -> Vec<Ack> {
        self.workers
            .iter_mut()
            .filter(|(_, b)| b.ack_due)
            .map(|(id, b)| {
                b.ack_due = false;
                Ack {
                    schema_version: SCHEMA_VERSION,
                    fleet: fleet.to_owned(),
                    worker_id: id.clone(),
                    runs: b
                        .runs
                        .iter()
                        .filter_map(|(&run_id, l)| {
                            Some(RunAck {
                                run_id,
                                highest_contiguous_seq: l.highest_contiguous()?,
                                transitions: l.transitions(),
                            })
                        })
                        .collect(),
                }
            })
            .collect()
    }

    /// Transitions folded per worker (over all its runs), sorted by worker id.
    pub(super) fn worker_transitions(&self) -> Vec<(String, u64)> {
        let mut out: Vec<(String, u64)> = self
            .workers
            .iter()
            .map(|(id, b)| {
                (
                    id.clone(),
                    b.runs.values().map(RunLedger::transitions).sum(),
                )
            })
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
