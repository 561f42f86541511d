//! Hostile transition payloads for the fault suite and the decoder fuzz corpus: every kind the
//! learner must refuse (and count) without touching its model. (The suite also replays
//! batches already sent, byte for byte, which the learner must drop as duplicates.) Built
//! against the receiving fleet's own environment ([`Target`]: its env-spec hash and model
//! sizes), each batch is wrong in one field only, so it gets past every check before that
//! one: out-of-range indices and NaN rewards reach the transition checks.
//!
//! Not here: a far-ahead sequence number on a *new* run id. The learner admits the first
//! batch of an unknown run at any sequence number, so such a batch with valid transitions is
//! folded; keeping unknown senders out is the access-control list's job (deploy/acl).

use super::cluster::{env, FLEET, SENDERS};
use super::report::FaultReport;
use agents::model::{Displacement, RamSpec, Transition};
use keyexprs::{encode, BatchStamp, FleetKeys, PackedTransitions, Source, SCHEMA_VERSION};
use rand::{Rng, RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::borrow::Cow;
use std::path::Path;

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
}

impl Hostile {
    /// Every kind.
    pub const ALL: [Hostile; 10] = [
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

impl Target {
    /// A payload of `kind`.
    pub fn payload(&self, kind: Hostile, rng: &mut impl Rng) -> Vec<u8> {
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
        let stamp = BatchStamp {
            fleet: self.fleet.clone(),
            env_hash: self.env_hash,
            source: if rng.random_bool(0.5) {
                Source::Sim
            } else {
                Source::Real
            },
            worker_id: format!("hostile{}", rng.random_range(0..4)),
            run_id: rng.next_u64(),
        };
        let mut b = stamp.batch(0, 0, 0, PackedTransitions::default());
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
                t.payload(kind, &mut rng),
            )?;
            n += 1;
        }
    }
    Ok(n)
}

/// Sends `n` hostile payloads, on the sim and real keys of every sender, then `replays`
/// (exact replays of earlier batches) on `w0`'s.
pub(super) async fn flood(
    router: &zenoh::Session,
    keys: &FleetKeys,
    target: &Target,
    replays: Vec<Vec<u8>>,
    n: usize,
    rng: &mut ChaCha8Rng,
    report: &mut FaultReport,
) -> anyhow::Result<()> {
    for i in 0..n {
        let kind = Hostile::ALL[rng.random_range(0..Hostile::ALL.len())];
        let source = if i % 2 == 0 {
            Source::Sim
        } else {
            Source::Real
        };
        let key = keys.transitions(source, SENDERS[i % SENDERS.len()])?;
        router
            .put(&key, target.payload(kind, rng))
            .await
            .map_err(anyhow::Error::from_boxed)?;
        report.hostile_sent += 1;
    }
    for p in replays {
        router
            .put(keys.transitions(Source::Sim, "w0")?, p)
            .await
            .map_err(anyhow::Error::from_boxed)?;
        report.replays_sent += 1;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use learner::{IngestConfig, Ingestor};
    use rand::SeedableRng;

    #[test]
    fn every_hostile_kind_is_refused_and_leaves_the_counts_alone() {
        let spec = RamSpec {
            n_states: 16,
            n_actions: 4,
            n_outcomes: 5,
        };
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
        for kind in Hostile::ALL {
            for _ in 0..50 {
                let p = t.payload(kind, &mut rng);
                assert!(ing.ingest(&p).is_err(), "{kind:?} accepted");
            }
        }
        assert_eq!(ing.state().rejected.total(), 50 * Hostile::ALL.len() as u64);
        assert_eq!(ing.state().sim.total() + ing.state().real.total(), 0.0);
    }
}
