//! Decoder fuzzing with a fixed budget: the kept corpus of hostile payloads
//! (deploy/faults/corpus, written by `snakectl faults --write-corpus`) and proptest mutations
//! of it and of valid batches go through the learner's ingest path. Nothing panics; every
//! hostile payload is refused with the right kind and leaves the counts untouched.

use agents::model::Transition;
use deploy::faults::{Hostile, CORPUS_SENDER};
use keyexprs::{encode, BatchStamp, FleetKeys, PackedTransitions, Source};
use learner::{IngestConfig, Ingestor, Reject};
use proptest::prelude::*;
use std::path::PathBuf;

fn ingestor() -> Ingestor {
    let t = deploy::faults::target().unwrap();
    Ingestor::new(IngestConfig {
        fleet: t.fleet,
        env_hash: t.env_hash,
        spec: t.spec,
    })
}

/// The key of `(source, worker)` in the suite's fleet.
fn key_of((source, worker): (Source, &str)) -> String {
    let t = deploy::faults::target().unwrap();
    FleetKeys::new(&t.fleet)
        .unwrap()
        .transitions(source, worker)
        .unwrap()
}

/// The key [`valid_batch`]es come from.
fn w0() -> String {
    key_of((Source::Sim, "w0"))
}

fn corpus() -> Vec<(String, Vec<u8>)> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("faults/corpus");
    let mut out: Vec<(String, Vec<u8>)> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| {
            let p = e.unwrap().path();
            let name = p.file_name().unwrap().to_string_lossy().into_owned();
            (name, std::fs::read(&p).unwrap())
        })
        .collect();
    out.sort();
    out
}

fn valid_batch(seq: u64, n: usize) -> Vec<u8> {
    let t = deploy::faults::target().unwrap();
    let ts: Vec<Transition> = (0..n)
        .map(|i| Transition {
            state: (i % t.spec.n_states) as u32,
            action: (i % t.spec.n_actions) as u16,
            outcome: (i % t.spec.n_outcomes) as u16,
            reward: -0.01,
            displacement: None,
        })
        .collect();
    encode(
        &BatchStamp {
            fleet: t.fleet.clone(),
            env_hash: t.env_hash,
            source: Source::Sim,
            worker_id: "w0".into(),
            run_id: 5,
        }
        .batch(seq, 0, 0, PackedTransitions::from_transitions(&ts)),
    )
    .unwrap()
}

#[test]
fn every_corpus_payload_is_refused_with_its_kind() {
    let files = corpus();
    assert_eq!(
        files.len(),
        3 * (Hostile::ALL.len() - 1),
        "the corpus is incomplete"
    );
    let mut ing = ingestor();
    let key = key_of(CORPUS_SENDER);
    for (name, bytes) in &files {
        let kind = Hostile::ALL
            .into_iter()
            .find(|k| name.starts_with(&format!("{}-", k.name())))
            .unwrap_or_else(|| panic!("unknown corpus file {name}"));
        let err = ing.ingest(&key, bytes).expect_err(name);
        let ok = match kind {
            Hostile::WrongSchema => matches!(err, Reject::WrongSchema { .. }),
            Hostile::WrongEnvHash => matches!(err, Reject::WrongEnvHash { .. }),
            Hostile::WrongFleet => matches!(err, Reject::WrongFleet { .. }),
            Hostile::OutOfRange
            | Hostile::NanReward
            | Hostile::BadDisplacement
            | Hostile::BadWorkerId
            | Hostile::LowWaterJump
            | Hostile::SeqMax => {
                matches!(err, Reject::Invalid { .. })
            }
            Hostile::SourceSpoof | Hostile::Impersonation => {
                matches!(err, Reject::KeyMismatch { .. })
            }
            Hostile::Garbage | Hostile::Truncated | Hostile::Oversize => {
                matches!(err, Reject::Malformed(_) | Reject::WrongSchema { .. })
            }
        };
        assert!(ok, "{name}: {err}");
    }
    assert_eq!(ing.state().rejected.total(), files.len() as u64);
    assert_eq!(ing.state().sim.total() + ing.state().real.total(), 0.0);
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]

    /// Mutated corpus entries and valid batches: no panic; a refused payload leaves the
    /// counts as they were; an accepted one adds exactly its transitions.
    #[test]
    fn mutations_never_panic_or_half_fold(
        pick in any::<prop::sample::Index>(),
        from_valid in any::<bool>(),
        edits in proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>(), 0u8..3), 1..8),
    ) {
        let files = corpus();
        let (key, mut bytes) = if from_valid {
            (w0(), valid_batch(0, 30))
        } else {
            (key_of(CORPUS_SENDER), files[pick.index(files.len())].1.clone())
        };
        for (at, byte, op) in edits {
            if bytes.is_empty() { bytes.push(byte); continue; }
            let i = at.index(bytes.len());
            match op {
                0 => bytes[i] ^= byte | 1,
                1 => bytes.truncate(i),
                _ => bytes.insert(i, byte),
            }
        }
        let mut ing = ingestor();
        ing.ingest(&w0(), &valid_batch(1, 10)).unwrap();
        let before = ing.state().sim.total() + ing.state().real.total();
        let after = |ing: &Ingestor| ing.state().sim.total() + ing.state().real.total();
        match ing.ingest(&key, &bytes) {
            Err(_) => prop_assert_eq!(after(&ing), before),
            Ok(learner::IngestOutcome::Folded { transitions, .. }) => {
                prop_assert_eq!(after(&ing), before + transitions as f64)
            }
            Ok(learner::IngestOutcome::Duplicate) => prop_assert_eq!(after(&ing), before),
        }
    }

    /// Every hostile payload the flood sends, for any seed, is refused.
    #[test]
    fn the_flood_is_always_refused(seed in any::<u64>()) {
        use rand::SeedableRng;
        let t = deploy::faults::target().unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut ing = ingestor();
        for kind in Hostile::ALL.into_iter().filter(|&k| k != Hostile::Oversize) {
            for sender in [(Source::Sim, "w1"), (Source::Real, "pi")] {
                let p = t.payload(kind, sender, &mut rng);
                prop_assert!(ing.ingest(&key_of(sender), &p).is_err(), "{:?}", kind);
            }
        }
        prop_assert_eq!(ing.state().sim.total() + ing.state().real.total(), 0.0);
    }
}
