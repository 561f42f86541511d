//! The ingest core: decode, validate, de-duplicate and fold transition batches into the
//! sim and real count tables. No allocation per transition; one per new worker or run.
//!
//! A batch is checked whole before anything is folded, so a bad batch never touches the
//! counts: schema version, fleet, env-spec hash, then duplicate by `(worker, run id, seq)`,
//! then every transition's indices and reward.

use crate::ledger::{Admission, RunLedger};
use agents::model::{CountTable, RamError, RamSpec};
use keyexprs::{Ack, CodecError, RejectCounts, RunAck, SCHEMA_VERSION, Source, TransitionBatch, WorkerLag, decode};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use thiserror::Error;

/// Why a batch was refused. Each kind has its own counter in [`RejectCounts`].
#[derive(Debug, Clone, PartialEq, Error)]
pub enum Reject {
    /// The payload does not decode.
    #[error("malformed batch: {0}")]
    Malformed(String),
    /// Another schema version.
    #[error("batch of schema version {got}, expected {SCHEMA_VERSION}")]
    WrongSchema {
        /// The version it carries.
        got: u16,
    },
    /// Drawn from another environment spec.
    #[error("batch with env-spec hash {got:#018x}, expected {expected:#018x}")]
    WrongEnvHash {
        /// The hash it carries.
        got: u64,
        /// Ours.
        expected: u64,
    },
    /// From another fleet.
    #[error("batch of fleet {got:?}, expected {expected:?}")]
    WrongFleet {
        /// The fleet it names.
        got: String,
        /// Ours.
        expected: String,
    },
    /// Decodes but holds a bad transition or an impossible sequence number.
    #[error("invalid batch from {worker}: {reason}")]
    Invalid {
        /// The sender.
        worker: String,
        /// What was wrong.
        reason: String,
    },
}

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
    /// Our fleet.
    pub fleet: String,
    /// Our env-spec hash.
    pub env_hash: u64,
    /// The model's sizes.
    pub spec: RamSpec,
}

/// Per-worker bookkeeping: its runs and its policy lag.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
struct WorkerBook {
    runs: HashMap<u64, RunLedger>,
    lag: LagStats,
    ack_due: bool,
}

/// Running min / mean / max of `published version - acting version` over batches.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
struct LagStats {
    batches: u64,
    sum: u64,
    min: u64,
    max: u64,
}

impl LagStats {
    fn add(&mut self, lag: u64) {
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
    workers: HashMap<String, WorkerBook>,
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
}

/// Folds batches into an [`IngestState`].
#[derive(Debug, Clone)]
pub struct Ingestor {
    cfg: IngestConfig,
    state: IngestState,
    published_version: u64,
}

impl Ingestor {
    /// An ingestor with empty counts.
    pub fn new(cfg: IngestConfig) -> Self {
        let state = IngestState::new(cfg.spec);
        Ingestor {
            cfg,
            state,
            published_version: 0,
        }
    }

    /// Resumes from a checkpointed state (its tables must have our sizes).
    pub fn resume(cfg: IngestConfig, state: IngestState) -> Result<Self, RamError> {
        cfg.spec.check_same(state.sim.spec())?;
        cfg.spec.check_same(state.real.spec())?;
        Ok(Ingestor {
            cfg,
            state,
            published_version: 0,
        })
    }

    /// The state.
    pub fn state(&self) -> &IngestState {
        &self.state
    }

    /// Tells the ingestor the latest published policy version (for the lag statistics).
    pub fn set_published_version(&mut self, v: u64) {
        self.published_version = v;
    }

    /// Decodes, checks and folds one payload. Rejections are counted here.
    pub fn ingest(&mut self, payload: &[u8]) -> Result<IngestOutcome, Reject> {
        let out = self.try_ingest(payload);
        if let Err(e) = &out {
            let r = &mut self.state.rejected;
            match e {
                Reject::Malformed(_) => r.malformed += 1,
                Reject::WrongSchema { .. } => r.wrong_schema += 1,
                Reject::WrongEnvHash { .. } => r.wrong_env_hash += 1,
                Reject::WrongFleet { .. } => r.wrong_fleet += 1,
                Reject::Invalid { .. } => r.invalid += 1,
            }
        }
        out
    }

    fn try_ingest(&mut self, payload: &[u8]) -> Result<IngestOutcome, Reject> {
        let batch: TransitionBatch = decode(payload).map_err(|e| match e {
            CodecError::WrongSchema { got, .. } => Reject::WrongSchema { got },
            CodecError::Malformed(m) => Reject::Malformed(m),
        })?;
        if batch.schema_version != SCHEMA_VERSION {
            return Err(Reject::WrongSchema {
                got: batch.schema_version,
            });
        }
        if batch.fleet != self.cfg.fleet {
            return Err(Reject::WrongFleet {
                got: batch.fleet.into_owned(),
                expected: self.cfg.fleet.clone(),
            });
        }
        if batch.env_hash != self.cfg.env_hash {
            return Err(Reject::WrongEnvHash {
                got: batch.env_hash,
                expected: self.cfg.env_hash,
            });
        }
        let invalid = |reason: String| Reject::Invalid {
            worker: batch.worker_id.to_string(),
            reason,
        };
        if let Err(e) = keyexprs::check_segment("worker id", &batch.worker_id) {
            return Err(invalid(e.to_string()));
        }
        let ledger = self
            .state
            .workers
            .get(batch.worker_id.as_ref())
            .and_then(|w| w.runs.get(&batch.run_id));
        match ledger.map_or(Admission::New, |l| l.admit(batch.seq, batch.low_water)) {
            Admission::New => {}
            Admission::Duplicate => {
                // The sender resends because it missed an ack: send it again.
                if let Some(book) = self.state.workers.get_mut(batch.worker_id.as_ref()) {
                    book.ack_due = true;
                }
                self.state.duplicates += 1;
                return Ok(IngestOutcome::Duplicate);
            }
            Admission::TooFarAhead => {
                return Err(invalid(format!(
                    "seq {} too far past the first unacknowledged one",
                    batch.seq
                )))
            }
        }
        // The whole batch is checked before any of it is folded; the slow per-transition
        // check runs only on a bad batch, for the message.
        if !batch.transitions.all_valid(&self.cfg.spec) {
            let first_bad = batch
                .transitions
                .iter()
                .find_map(|t| t.validate(&self.cfg.spec).err())
                .map_or_else(
                    || "a transition failed validation".to_owned(),
                    |e| e.to_string(),
                );
            return Err(invalid(first_bad));
        }
        let (table, folded) = match batch.source {
            Source::Sim => (&mut self.state.sim, &mut self.state.sim_transitions),
            Source::Real => (&mut self.state.real, &mut self.state.real_transitions),
        };
        for t in batch.transitions.iter() {
            table.observe(&t, 1.0).map_err(|e| invalid(e.to_string()))?;
        }
        let n = batch.transitions.len();
        *folded += n as u64;
        self.state.batches += 1;
        let book = match self.state.workers.get_mut(batch.worker_id.as_ref()) {
            Some(b) => b,
            None => self
                .state
                .workers
                .entry(batch.worker_id.to_string())
                .or_default(),
        };
        book.runs
            .entry(batch.run_id)
            .or_default()
            .record(batch.seq, batch.low_water, n as u64);
        book.lag
            .add(self.published_version.saturating_sub(batch.policy_version));
        book.ack_due = true;
        Ok(IngestOutcome::Folded {
            source: batch.source,
            transitions: n,
        })
    }

    /// The acknowledgements due since the last call (one per worker with new batches).
    pub fn take_acks(&mut self) -> Vec<Ack> {
        let fleet = &self.cfg.fleet;
        self.state
            .workers
            .iter_mut()
            .filter(|(_, b)| b.ack_due)
            .map(|(id, b)| {
                b.ack_due = false;
                Ack {
                    schema_version: SCHEMA_VERSION,
                    fleet: fleet.clone(),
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
    pub fn worker_transitions(&self) -> Vec<(String, u64)> {
        let mut out: Vec<(String, u64)> = self
            .state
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
    pub fn lag(&self) -> Vec<WorkerLag> {
        let mut out: Vec<WorkerLag> = self
            .state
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

#[cfg(test)]
mod tests {
    use super::*;
    use agents::model::Transition;
    use keyexprs::{PackedTransitions, encode};
    use std::borrow::Cow;

    const SPEC: RamSpec = RamSpec {
        n_states: 4,
        n_actions: 2,
        n_outcomes: 3,
    };

    fn ingestor() -> Ingestor {
        Ingestor::new(IngestConfig {
            fleet: "f".into(),
            env_hash: 42,
            spec: SPEC,
        })
    }

    fn batch(seq: u64, ts: &[Transition]) -> TransitionBatch<'static> {
        TransitionBatch {
            schema_version: SCHEMA_VERSION,
            fleet: Cow::Borrowed("f"),
            env_hash: 42,
            source: Source::Sim,
            worker_id: Cow::Borrowed("w0"),
            run_id: 1,
            seq,
            low_water: 0,
            policy_version: 0,
            transitions: PackedTransitions::from_transitions(ts),
        }
    }

    fn t(state: u32, action: u16, outcome: u16) -> Transition {
        Transition {
            state,
            action,
            outcome,
            reward: 0.0,
        }
    }

    #[test]
    fn folds_dedups_and_acks() {
        let mut ing = ingestor();
        let b = encode(&batch(0, &[t(1, 1, 2), t(1, 1, 2), t(3, 0, 0)])).unwrap();
        assert_eq!(
            ing.ingest(&b),
            Ok(IngestOutcome::Folded {
                source: Source::Sim,
                transitions: 3
            })
        );
        assert_eq!(ing.ingest(&b), Ok(IngestOutcome::Duplicate));
        assert_eq!(ing.state().sim.get(1, 1, 2), 2.0);
        assert_eq!(ing.state().sim.total(), 3.0);
        assert_eq!(ing.state().duplicates, 1);
        let acks = ing.take_acks();
        assert_eq!(acks.len(), 1);
        assert_eq!(
            acks[0].runs,
            [RunAck {
                run_id: 1,
                highest_contiguous_seq: 0,
                transitions: 3
            }]
        );
        assert!(ing.take_acks().is_empty());
    }

    #[test]
    fn each_bad_kind_has_its_counter_and_leaves_counts_alone() {
        let mut ing = ingestor();
        let good = batch(0, &[t(0, 0, 0)]);
        let mut schema = good.clone();
        schema.schema_version = 9;
        let mut hash = good.clone();
        hash.env_hash = 7;
        let mut fleet = good.clone();
        fleet.fleet = Cow::Borrowed("other");
        let bad_state = batch(0, &[t(0, 0, 0), t(4, 0, 0)]);
        let mut nan = batch(0, &[t(0, 0, 0)]);
        nan.transitions = PackedTransitions::from_transitions(&[Transition {
            reward: f32::NAN,
            ..t(0, 0, 0)
        }]);
        assert!(matches!(
            ing.ingest(b"\x01garbage"),
            Err(Reject::Malformed(_))
        ));
        assert!(matches!(
            ing.ingest(&encode(&schema).unwrap()),
            Err(Reject::WrongSchema { got: 9 })
        ));
        assert!(matches!(
            ing.ingest(&encode(&hash).unwrap()),
            Err(Reject::WrongEnvHash { got: 7, .. })
        ));
        assert!(matches!(
            ing.ingest(&encode(&fleet).unwrap()),
            Err(Reject::WrongFleet { .. })
        ));
        assert!(matches!(
            ing.ingest(&encode(&bad_state).unwrap()),
            Err(Reject::Invalid { .. })
        ));
        assert!(matches!(
            ing.ingest(&encode(&nan).unwrap()),
            Err(Reject::Invalid { .. })
        ));
        assert_eq!(
            ing.state().rejected,
            RejectCounts {
                malformed: 1,
                wrong_schema: 1,
                wrong_env_hash: 1,
                wrong_fleet: 1,
                invalid: 2
            }
        );
        assert_eq!(ing.state().sim.total(), 0.0);
        assert!(ing.take_acks().is_empty());
        assert!(ing.ingest(&encode(&good).unwrap()).is_ok());
        assert_eq!(ing.state().sim.total(), 1.0);
    }

    #[test]
    fn real_counts_stay_apart_and_merge_weighted() {
        let mut ing = ingestor();
        let mut real = batch(0, &[t(2, 1, 1)]);
        real.source = Source::Real;
        real.worker_id = Cow::Borrowed("pi");
        ing.ingest(&encode(&real).unwrap()).unwrap();
        ing.ingest(&encode(&batch(0, &[t(2, 1, 1)])).unwrap())
            .unwrap();
        assert_eq!(ing.state().real.total(), 1.0);
        assert_eq!(ing.state().sim.total(), 1.0);
        let rule = crate::sim_to_real::SimToReal {
            prior_strength: f64::INFINITY,
            real_weight: 4.0,
        };
        let st = ing.state();
        assert_eq!(rule.merge(&st.sim, &st.real).unwrap().get(2, 1, 1), 5.0);
    }

    #[test]
    fn lag_is_tracked_per_worker() {
        let mut ing = ingestor();
        for (seq, (published, acted)) in [(5, 5), (9, 5), (9, 8)].into_iter().enumerate() {
            ing.set_published_version(published);
            let mut b = batch(seq as u64, &[t(0, 0, 0)]);
            b.policy_version = acted;
            ing.ingest(&encode(&b).unwrap()).unwrap();
        }
        let lag = &ing.lag()[0];
        assert_eq!((lag.min, lag.max, lag.batches), (0, 4, 3));
        assert!((lag.mean - 5.0 / 3.0).abs() < 1e-12);
    }
}
