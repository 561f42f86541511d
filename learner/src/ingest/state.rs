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
