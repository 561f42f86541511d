//! The ingest log and the state store: framing, torn tails, corrupt records, the choice
//! between appending and a snapshot, and a replay that gives back the acknowledged state.

use super::log;
use super::tests::scratch;
use super::{Checkpoint, StateStore};
use crate::ingest::{IngestConfig, IngestOutcome, Ingestor};
use agents::model::{RamSpec, Transition};
use keyexprs::{encode, BatchStamp, PackedTransitions, Source};
use std::fs;
use std::path::{Path, PathBuf};

const KEY: &str = "snake/f/v1/transitions/sim/w0";

/// A state of 20 000 cells: its snapshot dwarfs a round of small batches.
const LARGE: RamSpec = RamSpec::new(1000, 4, 5);

/// A state of 8 cells: a round of batches outgrows its snapshot.
const SMALL: RamSpec = RamSpec::new(2, 2, 2);

fn config(spec: RamSpec) -> IngestConfig {
    IngestConfig {
        fleet: "f".into(),
        env_hash: 42,
        spec,
    }
}

/// Batch `seq` of worker w0, `n` transitions spread over `spec`.
fn batch(spec: RamSpec, seq: u64, n: usize) -> Vec<u8> {
    let ts: Vec<Transition> = (0..n)
        .map(|i| Transition {
            state: ((seq as usize * 7 + i) % spec.n_states) as u32,
            action: (i % spec.n_actions) as u16,
            outcome: (i % spec.n_outcomes) as u16,
            reward: -0.5,
            displacement: None,
        })
        .collect();
    let stamp = BatchStamp {
        fleet: "f".into(),
        env_hash: 42,
        source: Source::Sim,
        worker_id: "w0".into(),
        run_id: 3,
    };
    encode(&stamp.batch(seq, 0, 0, PackedTransitions::from_transitions(&ts))).unwrap()
}

fn snapshot(ing: &Ingestor, version: u64) -> Checkpoint {
    Checkpoint {
        fleet: "f".into(),
        env_hash: 42,
        agent_config: None,
        epoch: 9,
        log_generation: 0,
        version,
        ingest: ing.state().clone(),
        agent: None,
    }
}

/// What a learner starting at `path` resumes: the snapshot, then the logs after it.
fn resume(path: &Path, spec: RamSpec) -> (Ingestor, u64) {
    let c = Checkpoint::load_durable(path, spec).unwrap().unwrap();
    (Ingestor::resume(config(spec), c.ingest).unwrap(), c.version)
}

/// A fresh learner state at a new scratch checkpoint `name`, and its store.
fn fresh(name: &str, spec: RamSpec) -> (PathBuf, Ingestor, StateStore) {
    let path = scratch(name);
    let ing = Ingestor::new(config(spec));
    let store = StateStore::start(&path, snapshot(&ing, 0)).unwrap();
    (path, ing, store)
}

/// Folds batch `seq` into `ing` and hands it to the store, as the ingest loop does.
fn fold(ing: &mut Ingestor, store: &mut StateStore, spec: RamSpec, seq: u64, n: usize) {
    let b = batch(spec, seq, n);
    assert!(matches!(
        ing.ingest(KEY, &b),
        Ok(IngestOutcome::Folded { .. })
    ));
    store.log_batch(KEY, &b);
}

#[test]
fn a_large_state_is_logged_between_snapshots_and_replays_to_what_was_synced() {
    let spec = LARGE;
    let (path, mut ing, mut store) = fresh("large", spec);
    let first = store.bytes_written();
    assert!(first > 100_000, "snapshot of {first} bytes");
    for seq in 0..10 {
        fold(&mut ing, &mut store, spec, seq, 5);
        store.log_version(seq + 1);
        store.sync(|| panic!("no snapshot is due")).unwrap();
    }
    // Ten rounds cost ten small appends, not ten snapshots.
    let appended = store.bytes_written() - first;
    assert!(appended < first / 10, "{appended} bytes appended");
    // A batch folded but not synced is not acknowledged, and not resumed either.
    fold(&mut ing, &mut store, spec, 10, 5);
    let (resumed, version) = resume(&path, spec);
    assert_eq!(resumed.state().sim_transitions, 50);
    assert_eq!(version, 10);
    drop(store);

    // Once the log outgrows the snapshot, the round writes a snapshot and a new log.
    let mut store = StateStore::start(&path, snapshot(&resumed, version)).unwrap();
    let mut ing = resumed;
    let mut seq = 11;
    while !store.snapshot_due() {
        fold(&mut ing, &mut store, spec, seq, 50);
        seq += 1;
    }
    let before = log::generations(&path).unwrap();
    store.sync(|| snapshot(&ing, version)).unwrap();
    let after = log::generations(&path).unwrap();
    assert_eq!(after.last(), Some(&(before.last().unwrap() + 1)));
    assert!(after.len() <= 3, "logs kept: {after:?}");
    let (resumed, _) = resume(&path, spec);
    assert_eq!(resumed.state(), ing.state());
}

#[test]
fn a_fresh_store_has_a_fallback_so_a_damaged_first_snapshot_loses_nothing_synced() {
    let spec = LARGE;
    let (path, mut ing, mut store) = fresh("first-damaged", spec);
    for seq in 0..5 {
        fold(&mut ing, &mut store, spec, seq, 5);
        store.sync(|| panic!("no snapshot is due")).unwrap();
    }
    drop(store);
    let mut bytes = fs::read(&path).unwrap();
    let mid = bytes.len() / 2;
    bytes[mid] ^= 0xff;
    fs::write(&path, bytes).unwrap();
    // The previous generation (the same fresh snapshot) plus the log: all 25 synced.
    let (resumed, _) = resume(&path, spec);
    assert_eq!(resumed.state(), ing.state());
    assert_eq!(resumed.state().sim_transitions, 25);
}

#[test]
fn a_small_state_is_snapshotted_at_every_round() {
    let spec = SMALL;
    let (path, mut ing, mut store) = fresh("small", spec);
    for seq in 0..5 {
        fold(&mut ing, &mut store, spec, seq, 200);
        assert!(store.snapshot_due());
        store.sync(|| snapshot(&ing, 0)).unwrap();
    }
    let (resumed, _) = resume(&path, spec);
    assert_eq!(resumed.state().sim_transitions, 1000);
    // The logs behind the previous snapshot are gone.
    assert!(log::generations(&path).unwrap().len() <= 2);
}

#[test]
fn a_torn_tail_is_cut_and_a_corrupt_record_kept_aside() {
    let spec = LARGE;
    let (path, mut ing, mut store) = fresh("damage", spec);
    for seq in 0..3 {
        fold(&mut ing, &mut store, spec, seq, 5);
        store.sync(|| panic!("no snapshot is due")).unwrap();
    }
    drop(store);
    let generation = *log::generations(&path).unwrap().last().unwrap();
    let file = log::log_path(&path, generation);
    let whole = fs::read(&file).unwrap();
    let record = whole.len() / 3;

    // A crash mid-append: the last record torn. Two batches come back, the tail is cut.
    fs::write(&file, &whole[..whole.len() - 3]).unwrap();
    let mut seen = 0;
    let stats = log::replay(&path, generation, |_| seen += 1).unwrap();
    assert_eq!((seen, stats.torn_bytes), (2, (record - 3) as u64));
    assert_eq!(fs::read(&file).unwrap().len(), 2 * record);

    // A flipped bit in the second record: the first comes back, the rest is kept aside.
    let mut bad = whole.clone();
    bad[record + 20] ^= 0x10;
    fs::write(&file, &bad).unwrap();
    let mut seen = 0;
    let stats = log::replay(&path, generation, |_| seen += 1).unwrap();
    assert_eq!((seen, stats.corrupt_bytes), (1, (2 * record) as u64));
    let mut aside = file.into_os_string();
    aside.push(".corrupt");
    assert_eq!(fs::read(PathBuf::from(aside)).unwrap(), &bad[record..]);
}
