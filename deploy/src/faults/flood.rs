//! Hostile transition payloads for the fault suite and the decoder fuzz corpus: every kind the
//! learner must refuse (and count) without touching its model. (The suite also replays
//! batches already sent, byte for byte, which the learner must drop as duplicates.) Built
//! against the receiving fleet's own environment ([`Target`]: its env-spec hash and model
//! sizes) and for the sender whose key it is put on, each batch is wrong in one field only,
//! so it gets past every check before that one: out-of-range indices and NaN rewards reach
//! the transition checks, a spoofed source or worker id reaches the key check.
//!
//! Not here: a far-ahead sequence number on a *new* run id. The learner admits the first
//! batch of an unknown run at any sequence number, so such a batch with valid transitions is
//! folded; keeping unknown senders out is the access-control list's job (deploy/acl).

use super::cluster::{env, FLEET, ROBOT, SENDERS, WORKERS};
use super::report::FaultReport;
use agents::model::{Displacement, RamSpec, Transition};
use keyexprs::runtime::MAX_MESSAGE_BYTES;
use keyexprs::{encode, BatchStamp, FleetKeys, PackedTransitions, Source, SCHEMA_VERSION};
use rand::{Rng, RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::borrow::Cow;
use std::path::Path;
use zenoh::qos::CongestionControl;

/// One kind of hostile payload.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Hostile {
    /// Random bytes.
    Garbage,
    /// A well-formed batch cut short.
    Truncated,
    /// Another schema version (the one before this, or a future one).
    WrongSchema,
    /// Another environment spec.
    WrongEnvHash,
    /// Another fleet.
    WrongFleet,
    /// A state, action or outcome out of range.
    OutOfRange,
    /// A non-finite reward.
    NanReward,
    /// A body displacement that is not finite or beyond its bound.
    BadDisplacement,
    /// A worker id that is not a key segment.
    BadWorkerId,
    /// One megabyte of random bytes.
    Oversize,
    /// A sim worker's batch that says `source: real` (or the robot's that says `sim`).
    SourceSpoof,
    /// A batch that names another worker than the one whose key it is put on.
    Impersonation,
    /// A `low_water` past the batch's own `seq + 1` (up to `u64::MAX`).
    LowWaterJump,
    /// `seq = u64::MAX`.
    SeqMax,
}

impl Hostile {
    /// Every kind.
    pub const ALL: [Hostile; 14] = [
        Hostile::Garbage,
        Hostile::Truncated,
        Hostile::WrongSchema,
        Hostile::WrongEnvHash,
        Hostile::WrongFleet,
        Hostile::OutOfRange,
        Hostile::NanReward,
        Hostile::BadDisplacement,
        Hostile::BadWorkerId,
        Hostile::Oversize,
        Hostile::SourceSpoof,
        Hostile::Impersonation,
        Hostile::LowWaterJump,
        Hostile::SeqMax,
    ];

    /// The name (the corpus file prefix).
    pub fn name(self) -> &'static str {
        match self {
            Hostile::Garbage => "garbage",
            Hostile::Truncated => "truncated",
            Hostile::WrongSchema => "wrong_schema",
            Hostile::WrongEnvHash => "wrong_env_hash",
            Hostile::WrongFleet => "wrong_fleet",
            Hostile::OutOfRange => "out_of_range",
            Hostile::NanReward => "nan_reward",
            Hostile::BadDisplacement => "bad_displacement",
            Hostile::BadWorkerId => "bad_worker_id",
            Hostile::Oversize => "oversize",
            Hostile::SourceSpoof => "source_spoof",
            Hostile::Impersonation => "impersonation",
            Hostile::LowWaterJump => "low_water_jump",
            Hostile::SeqMax => "seq_max",
        }
    }
}

/// What hostile batches are built against.
#[derive(Debug, Clone)]
pub struct Target {
    /// The fleet under attack.
    pub fleet: String,
    /// Its env-spec hash.
    pub env_hash: u64,
    /// Its model sizes.
    pub spec: RamSpec,
}

/// The sender the corpus payloads are built for: the corpus is ingested on its key.
pub const CORPUS_SENDER: (Source, &str) = (Source::Sim, "hostile0");

impl Target {
    /// A payload of `kind` from `sender` (`(source, worker id)`), to be put on its key.
    pub fn payload(&self, kind: Hostile, sender: (Source, &str), rng: &mut impl Rng) -> Vec<u8> {
        let (source, worker_id) = sender;
        let random = |rng: &mut dyn RngCore, n: usize| {
            let mut v = vec![0u8; n];
            rng.fill_bytes(&mut v);
            v
        };
        let n_states = self.spec.n_states as u32;
        let good = |rng: &mut dyn RngCore| Transition {
            state: rng.next_u32() % n_states,
            action: (rng.next_u32() % self.spec.n_actions as u32) as u16,
            outcome: (rng.next_u32() % self.spec.n_outcomes as u32) as u16,
            reward: 0.0,
            displacement: None,
        };
        let mut ts: Vec<Transition> = (0..1 + rng.random_range(0..40))
            .map(|_| good(rng))
            .collect();
        let stamp = self.new_stamp((source, worker_id), rng);
        let seq = rng.random_range(0..1000);
        let mut b = stamp.batch(seq, seq, 0, PackedTransitions::default());
        match kind {
            Hostile::Garbage => {
                let n = rng.random_range(0..512);
                return random(rng, n);
            }
            Hostile::Oversize => return random(rng, 1 << 20),
            Hostile::Truncated => {}
            Hostile::WrongSchema => {
                b.schema_version = if rng.random_bool(0.5) {
                    SCHEMA_VERSION - 1
                } else {
                    SCHEMA_VERSION + 1 + rng.random_range(0..100)
                }
            }
            Hostile::WrongEnvHash => b.env_hash = self.env_hash ^ 0xa5a5_5a5a_0ff0_f00f,
            Hostile::WrongFleet => b.fleet = Cow::Owned(format!("{}-other", self.fleet)),
            Hostile::OutOfRange => {
                let i = rng.random_range(0..ts.len());
                match rng.random_range(0..3) {
                    0 => ts[i].state = n_states + rng.random_range(0..1000),
                    1 => ts[i].action = self.spec.n_actions as u16,
                    _ => ts[i].outcome = u16::MAX,
                }
            }
            Hostile::NanReward => {
                let i = rng.random_range(0..ts.len());
                ts[i].reward = [f32::NAN, f32::INFINITY, f32::NEG_INFINITY][i % 3];
            }
            Hostile::BadDisplacement => {
                let i = rng.random_range(0..ts.len());
                let bad = [f32::NAN, f32::INFINITY, 2.0 * Displacement::MAX_M][i % 3];
                ts[i].displacement = Some(Displacement {
                    forward_m: bad,
                    ..Displacement::default()
                });
            }
            Hostile::BadWorkerId => b.worker_id = Cow::Borrowed("../../learner"),
            Hostile::SourceSpoof => {
                b.source = match source {
                    Source::Sim => Source::Real,
                    Source::Real => Source::Sim,
                }
            }
            Hostile::Impersonation => {
                let other = if worker_id == ROBOT {
                    SENDERS[0]
                } else {
                    ROBOT
                };
                b.worker_id = Cow::Borrowed(other);
            }
            Hostile::LowWaterJump => {
                b.low_water = [seq + 2, 1 << 40, u64::MAX][rng.random_range(0..3)];
            }
            Hostile::SeqMax => b.seq = u64::MAX,
        }
        b.transitions = PackedTransitions::from_transitions(&ts);
        let mut bytes = encode(&b).unwrap_or_default();
        if kind == Hostile::Truncated {
            bytes.truncate(rng.random_range(0..bytes.len().max(1)));
        }
        bytes
    }
}

/// The fault suite's fleet and environment, as the hostile payloads target them.
pub fn target() -> anyhow::Result<Target> {
    let spec = env().spec()?;
    Ok(Target {
        fleet: FLEET.into(),
        env_hash: spec.fingerprint(),
        spec: *spec.ram.spec(),
    })
}

/// Writes `<kind>-<n>.bin` for every hostile kind but [`Hostile::Oversize`].
pub fn write_corpus(dir: &Path, seed: u64) -> anyhow::Result<usize> {
    std::fs::create_dir_all(dir)?;
    let t = target()?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut n = 0;
    for kind in Hostile::ALL.into_iter().filter(|&k| k != Hostile::Oversize) {
        for i in 0..3 {
            std::fs::write(
                dir.join(format!("{}-{i}.bin", kind.name())),
                t.payload(kind, CORPUS_SENDER, &mut rng),
            )?;
            n += 1;
        }
    }
    Ok(n)
}

/// Fresh runs of one flood on each sim worker's key: four times the open runs a worker's
/// book keeps, so the flood retires the worker's live run (which must still dedup and
/// resume), and below the retired marks it remembers.
const RUN_FLOOD: usize = 4 * learner::MAX_OPEN_RUNS;

impl Target {
    /// The stamp of a new run (a random run id) of `sender` (`(source, worker id)`).
    fn new_stamp(&self, sender: (Source, &str), rng: &mut impl Rng) -> BatchStamp {
        BatchStamp {
            fleet: self.fleet.clone(),
            env_hash: self.env_hash,
            source: sender.0,
            worker_id: sender.1.to_owned(),
            run_id: rng.next_u64(),
        }
    }

    /// An empty but well-formed batch of a new run of sim worker `worker`: a run-id flood
    /// folds nothing, and must leave the worker's real runs counted once.
    fn new_run(&self, worker: &str, rng: &mut impl Rng) -> Vec<u8> {
        let stamp = self.new_stamp((Source::Sim, worker), rng);
        encode(&stamp.batch(0, 0, 0, PackedTransitions::default())).unwrap_or_default()
    }

    /// A well-formed batch of valid transitions larger than any session reassembles
    /// ([`MAX_MESSAGE_BYTES`]): dropped before it reaches the learner.
    fn oversize_batch(&self, worker: &str, rng: &mut impl Rng) -> Vec<u8> {
        let stamp = self.new_stamp((Source::Sim, worker), rng);
        let mut ts = PackedTransitions::default();
        let t = Transition::default();
        let mut bytes = Vec::new();
        while bytes.len() <= MAX_MESSAGE_BYTES {
            for _ in 0..ts.len().max(1 << 16) {
                ts.push(&t);
            }
            bytes = encode(&stamp.batch(0, 0, 0, ts.view())).unwrap_or_default();
        }
        bytes
    }
}

/// Sends `n` hostile payloads, each on the own key of one of the suite's senders (so a
/// spoof comes from inside the fleet, as the access-control list lets it), a run-id flood
/// ([`RUN_FLOOD`] new runs) on each sim worker's key, one well-formed batch above the
/// message limit, then `replays` (exact replays of earlier batches, each on the key it
/// first came on).
pub(super) async fn flood(
    router: &zenoh::Session,
    keys: &FleetKeys,
    target: &Target,
    replays: Vec<(String, Vec<u8>)>,
    n: usize,
    rng: &mut ChaCha8Rng,
    report: &mut FaultReport,
) -> anyhow::Result<()> {
    for i in 0..n {
        let kind = Hostile::ALL[rng.random_range(0..Hostile::ALL.len())];
        let worker_id = SENDERS[i % SENDERS.len()];
        let source = if worker_id == ROBOT {
            Source::Real
        } else {
            Source::Sim
        };
        let key = keys.transitions(source, worker_id)?;
        put_blocking(router, &key, target.payload(kind, (source, worker_id), rng)).await?;
        report.hostile_sent += 1;
    }
    for worker in WORKERS {
        let key = keys.transitions(Source::Sim, worker)?;
        for _ in 0..RUN_FLOOD {
            put_blocking(router, &key, target.new_run(worker, rng)).await?;
            report.hostile_sent += 1;
        }
    }
    let key = keys.transitions(Source::Sim, WORKERS[0])?;
    put_blocking(router, &key, target.oversize_batch(WORKERS[0], rng)).await?;
    report.hostile_sent += 1;
    for (key, p) in replays {
        put_blocking(router, &key, p).await?;
        report.replays_sent += 1;
    }
    Ok(())
}

/// Puts `payload` on `key`, waiting for room in the session's queue instead of dropping it
/// under congestion (Zenoh's default for a put): the suite counts what it sent, and a
/// replay dropped behind the oversize batch would hide a learner that folds it twice.
async fn put_blocking(router: &zenoh::Session, key: &str, payload: Vec<u8>) -> anyhow::Result<()> {
    router
        .put(key, payload)
        .congestion_control(CongestionControl::Block)
        .await
        .map_err(anyhow::Error::from_boxed)
}

#[cfg(test)]
mod tests {
    use super::*;
    use learner::{IngestConfig, Ingestor};
    use rand::SeedableRng;

    #[test]
    fn every_hostile_kind_is_refused_and_leaves_the_counts_alone() {
        let spec = RamSpec::new(16, 4, 5);
        let t = Target {
            fleet: "f".into(),
            env_hash: 99,
            spec,
        };
        let mut ing = Ingestor::new(IngestConfig {
            fleet: "f".into(),
            env_hash: 99,
            spec,
        });
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let keys = FleetKeys::new("f").unwrap();
        for kind in Hostile::ALL {
            for i in 0..50 {
                let sender = [(Source::Sim, "w1"), (Source::Real, ROBOT)][i % 2];
                let key = keys.transitions(sender.0, sender.1).unwrap();
                let p = t.payload(kind, sender, &mut rng);
                assert!(ing.ingest(&key, &p).is_err(), "{kind:?} accepted");
            }
        }
        assert_eq!(ing.state().rejected.total(), 50 * Hostile::ALL.len() as u64);
        assert_eq!(ing.state().sim.total() + ing.state().real.total(), 0.0);
    }
}
