//! The journal's crash-safety, bound and exactly-once tests.

use super::*;
use agents::model::Transition;
use keyexprs::{
    encode, BatchStamp, PackedTransitions, RunAck, Source, TransitionBatch, SCHEMA_VERSION,
};

pub(crate) fn batch_bytes(run_id: u64, seq: u64, n: usize) -> Vec<u8> {
    let ts: Vec<Transition> = (0..n)
        .map(|i| Transition {
            state: (seq as u32) * 10 + i as u32,
            action: 1,
            outcome: 2,
            reward: -0.01,
            displacement: None,
        })
        .collect();
    let stamp = BatchStamp {
        fleet: "f".into(),
        env_hash: 9,
        source: Source::Real,
        worker_id: "pi".into(),
        run_id,
    };
    encode(&stamp.batch(seq, 0, 1, PackedTransitions::from_transitions(&ts))).unwrap()
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("journal-{name}-{}", std::process::id()));
    let _ = fs::remove_dir_all(&d);
    d
}

/// A journal in `dir` (64 KiB segments) holding batches `0..n` of run 1, two transitions
/// each.
fn filled(dir: &Path, n: u64) -> Journal {
    let mut j = Journal::open(dir, 1 << 20, 1 << 16, true).unwrap();
    for seq in 0..n {
        j.append(1, seq, 2, &batch_bytes(1, seq, 2)).unwrap();
    }
    j
}

fn ack(run_id: u64, hc: u64) -> Ack {
    Ack {
        schema_version: SCHEMA_VERSION,
        fleet: "f".into(),
        worker_id: "pi".into(),
        learner_id: "learner".into(),
        epoch: 1,
        durable: true,
        runs: vec![RunAck {
            run_id,
            highest_contiguous_seq: hc,
            transitions: 0,
        }],
    }
}

#[test]
fn everything_survives_a_reopen_and_acks_free_segments() {
    let dir = tmp("reopen");
    let mut j = Journal::open(&dir, 1 << 20, 1024, true).unwrap();
    for seq in 0..40 {
        j.append(7, seq, 3, &batch_bytes(7, seq, 3)).unwrap();
    }
    let segs = fs::read_dir(&dir).unwrap().count();
    assert!(segs > 2, "{segs} segments");
    drop(j);
    let mut j = Journal::open(&dir, 1 << 20, 1024, true).unwrap();
    assert_eq!(j.counters.recovered_batches, 40);
    assert_eq!(j.unacked_transitions(), 120);
    assert_eq!(j.due(Instant::now(), Duration::from_secs(1000)).len(), 40);
    j.ack(&ack(7, 39)).unwrap();
    assert_eq!(j.unacked_batches(), 0);
    // Only the trusted learner's epoch is left.
    let left: Vec<_> = fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(left, [trust::TRUST_FILE]);
    assert_eq!(j.bytes(), 0);
    fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_torn_tail_is_cut_off_never_misread() {
    let dir = tmp("torn");
    filled(&dir, 5);
    let path = segment_path(&dir, 0);
    let full = fs::read(&path).unwrap();
    let record = RECORD_HEADER as usize + batch_bytes(1, 4, 2).len();
    // Cut inside the last record at every possible byte: 4 batches come back, each intact.
    for cut in 1..record {
        fs::write(&path, &full[..full.len() - cut]).unwrap();
        let mut j = Journal::open(&dir, 1 << 20, 1 << 16, true).unwrap();
        assert_eq!(j.counters.recovered_batches, 4, "cut {cut}");
        assert_eq!(j.counters.torn_bytes, (record - cut) as u64, "cut {cut}");
        let sent = j.due(Instant::now(), Duration::ZERO);
        for (seq, p) in sent.iter().enumerate() {
            assert_eq!(p, &batch_bytes(1, seq as u64, 2));
        }
        assert_eq!(
            fs::metadata(&path).unwrap().len(),
            (full.len() - record) as u64
        );
        drop(j);
        fs::write(&path, &full).unwrap();
    }
    fs::remove_dir_all(&dir).unwrap();
}

/// The files in `dir`'s quarantine, with their bytes.
fn quarantined(dir: &Path) -> Vec<Vec<u8>> {
    match fs::read_dir(dir.join(QUARANTINE)) {
        Err(_) => Vec::new(),
        Ok(entries) => entries
            .map(|e| fs::read(e.unwrap().path()).unwrap())
            .collect(),
    }
}

#[test]
fn a_bad_crc_record_is_skipped_and_the_rest_is_read() {
    let dir = tmp("bad-crc");
    filled(&dir, 5);
    let path = segment_path(&dir, 0);
    let record = RECORD_HEADER as usize + batch_bytes(1, 0, 2).len();
    // Flip a payload byte of the middle record (seq 2): its CRC fails.
    let mut data = fs::read(&path).unwrap();
    data[SEGMENT_HEADER as usize + 2 * record + RECORD_HEADER as usize + 3] ^= 0x40;
    fs::write(&path, &data).unwrap();
    let mut j = Journal::open(&dir, 1 << 20, 1 << 16, true).unwrap();
    assert_eq!(j.counters.recovered_batches, 4);
    assert_eq!(j.counters.corrupt_records, 1);
    assert_eq!(j.counters.corrupt_bytes, record as u64);
    assert_eq!(j.counters.torn_bytes, 0);
    let sent = j.due(Instant::now(), Duration::ZERO);
    let want: Vec<Vec<u8>> = [0, 1, 3, 4].map(|s| batch_bytes(1, s, 2)).to_vec();
    assert_eq!(sent, want, "the records after the bad one are read");
    // The segment as found is kept aside.
    assert_eq!(quarantined(&dir), vec![data]);
    // Acknowledging everything frees the segment; the quarantine stays for a person.
    j.ack(&ack(1, 4)).unwrap();
    assert!(!path.exists());
    assert_eq!(quarantined(&dir).len(), 1);
    fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_segment_of_another_format_or_a_bad_header_is_quarantined_not_deleted() {
    for (what, edit) in [
        ("a newer format", (4usize, 2u8)),
        ("no magic", (0usize, b'X')),
    ] {
        let dir = tmp("foreign");
        filled(&dir, 3);
        let path = segment_path(&dir, 0);
        let mut data = fs::read(&path).unwrap();
        data[edit.0] = edit.1;
        fs::write(&path, &data).unwrap();
        let mut j = Journal::open(&dir, 1 << 20, 1 << 16, true).unwrap();
        assert_eq!(j.counters.quarantined_segments, 1, "{what}");
        assert_eq!(j.counters.recovered_batches, 0, "{what}");
        assert!(!path.exists(), "{what}: left in place");
        assert_eq!(
            quarantined(&dir),
            vec![data],
            "{what}: not kept byte for byte"
        );
        // The journal goes on in a fresh segment.
        j.append(2, 0, 1, &batch_bytes(2, 0, 1)).unwrap();
        drop(j);
        let j = Journal::open(&dir, 1 << 20, 1 << 16, true).unwrap();
        assert_eq!(j.counters.recovered_batches, 1, "{what}");
        assert_eq!(
            j.counters.quarantined_segments, 0,
            "{what}: quarantined twice"
        );
        fs::remove_dir_all(&dir).unwrap();
    }
}

#[test]
fn an_impossible_length_keeps_the_segment_as_found_and_counts_the_rest() {
    let dir = tmp("bad-len");
    filled(&dir, 4);
    let path = segment_path(&dir, 0);
    let record = RECORD_HEADER as usize + batch_bytes(1, 0, 2).len();
    let mut data = fs::read(&path).unwrap();
    let at = SEGMENT_HEADER as usize + record;
    data[at..at + 4].copy_from_slice(&u32::MAX.to_le_bytes());
    fs::write(&path, &data).unwrap();
    let j = Journal::open(&dir, 1 << 20, 1 << 16, true).unwrap();
    assert_eq!(j.counters.recovered_batches, 1);
    assert_eq!(j.counters.corrupt_bytes, 3 * record as u64);
    assert_eq!(quarantined(&dir), vec![data]);
    fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_torn_segment_header_is_removed() {
    let dir = tmp("torn-header");
    fs::create_dir_all(&dir).unwrap();
    fs::write(segment_path(&dir, 0), &MAGIC[..3]).unwrap();
    let j = Journal::open(&dir, 1 << 20, 1 << 16, true).unwrap();
    assert_eq!(j.counters.torn_bytes, 3);
    assert_eq!(j.counters.quarantined_segments, 0);
    assert!(!segment_path(&dir, 0).exists());
    fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn the_bound_refuses_and_counts_never_drops() {
    let dir = tmp("bound");
    let mut j = Journal::open(&dir, 4096, 1024, false).unwrap();
    let mut seq = 0;
    while j.append(3, seq, 1, &batch_bytes(3, seq, 1)).is_ok() {
        seq += 1;
    }
    assert!(j.bytes() <= 4096);
    assert_eq!(j.counters.refused_appends, 1);
    assert_eq!(j.unacked_batches(), seq);
    assert!(matches!(
        j.append(3, seq, 1, &batch_bytes(3, seq, 1)),
        Err(JournalError::Full { .. })
    ));
    j.ack(&ack(3, seq / 2)).unwrap();
    assert!(j.append(3, seq, 1, &batch_bytes(3, seq, 1)).is_ok());
    assert_eq!(j.lowest_pending(3), Some(seq / 2 + 1));
    fs::remove_dir_all(&dir).unwrap();
}

/// A journal written before the schema-2 upgrade: its unacknowledged batches are resent in
/// the current schema, with every transition, and nothing is cut.
#[test]
fn batches_of_the_previous_schema_are_upgraded_not_lost() {
    let dir = tmp("upgrade");
    let old = keyexprs::TransitionBatchV1 {
        schema_version: 1,
        fleet: "f".into(),
        env_hash: 9,
        source: Source::Real,
        worker_id: "pi".into(),
        run_id: 4,
        seq: 0,
        low_water: 0,
        policy_version: 1,
        transitions: [
            3u32.to_le_bytes().as_slice(),
            &[1, 0, 2, 0],
            &0.5f32.to_le_bytes(),
        ]
        .concat(),
    };
    let mut j = Journal::open(&dir, 1 << 20, 1024, true).unwrap();
    j.append(4, 0, 1, &postcard::to_allocvec(&old).unwrap())
        .unwrap();
    drop(j);
    let mut j = Journal::open(&dir, 1 << 20, 1024, true).unwrap();
    assert_eq!(j.counters.torn_bytes, 0);
    assert_eq!(
        (j.counters.recovered_batches, j.counters.upgraded_batches),
        (1, 1)
    );
    let due = j.due(Instant::now(), Duration::from_secs(1000));
    assert_eq!(due.len(), 1);
    let b: TransitionBatch = keyexprs::decode(&due[0]).unwrap();
    assert_eq!((b.run_id, b.seq, b.source), (4, 0, Source::Real));
    assert_eq!(
        b.transitions.iter().collect::<Vec<_>>(),
        [Transition::discrete(3, 1, 2, 0.5)]
    );
    j.ack(&ack(4, 0)).unwrap();
    assert_eq!(j.unacked_transitions(), 0);
    fs::remove_dir_all(&dir).unwrap();
}

/// A journal written by a schema-2 bridge (before the off-cell flag): its unacknowledged
/// batches are resent in the current schema, byte for byte apart from the version.
#[test]
fn batches_of_schema_2_are_upgraded_not_lost() {
    let dir = tmp("upgrade-2");
    let mut v2 = batch_bytes(5, 0, 3);
    assert_eq!(v2[0], SCHEMA_VERSION as u8);
    v2[0] = 2;
    let mut j = Journal::open(&dir, 1 << 20, 1024, true).unwrap();
    j.append(5, 0, 3, &v2).unwrap();
    drop(j);
    let mut j = Journal::open(&dir, 1 << 20, 1024, true).unwrap();
    assert_eq!(
        (j.counters.recovered_batches, j.counters.upgraded_batches),
        (1, 1)
    );
    let due = j.due(Instant::now(), Duration::from_secs(1000));
    assert_eq!(due, [batch_bytes(5, 0, 3)]);
    j.ack(&ack(5, 0)).unwrap();
    assert_eq!(j.unacked_transitions(), 0);
    fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_segment_id_without_successor_is_an_error_not_a_wrap() {
    let dir = tmp("ids");
    let mut j = Journal::open(&dir, 1 << 20, 1 << 20, true).unwrap();
    j.append(1, 0, 3, &batch_bytes(1, 0, 3)).unwrap();
    drop(j);
    fs::rename(segment_path(&dir, 0), segment_path(&dir, u64::MAX)).unwrap();
    let mut j = Journal::open(&dir, 1 << 20, 1 << 20, true).unwrap();
    assert_eq!(j.counters.recovered_batches, 1);
    let err = j.append(1, 1, 3, &batch_bytes(1, 1, 3)).unwrap_err();
    assert!(
        matches!(err, JournalError::SegmentIdsExhausted(u64::MAX)),
        "{err}"
    );
    // Nothing was lost: the recovered batch is still pending.
    assert_eq!(j.unacked_transitions(), 3);
    fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_batch_found_in_two_segments_counts_once_and_both_are_freed() {
    let dir = tmp("twice");
    filled(&dir, 3);
    // A copy of the segment under the next id (a restored backup, say).
    fs::copy(segment_path(&dir, 0), segment_path(&dir, 1)).unwrap();
    let mut j = Journal::open(&dir, 1 << 20, 1 << 16, true).unwrap();
    assert_eq!(j.unacked_batches(), 3);
    assert_eq!(j.unacked_transitions(), 6);
    j.ack(&ack(1, 2)).unwrap();
    assert!(!segment_path(&dir, 0).exists(), "the first segment leaked");
    assert!(!segment_path(&dir, 1).exists(), "the copy leaked");
    assert_eq!(j.bytes(), 0);
    fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_restart_does_not_resend_what_was_acknowledged() {
    let dir = tmp("watermark");
    let mut j = filled(&dir, 5);
    // 0..=2 acknowledged; the segment stays, for 3 and 4.
    j.ack(&ack(1, 2)).unwrap();
    assert!(segment_path(&dir, 0).exists());
    drop(j);
    let mut j = Journal::open(&dir, 1 << 20, 1 << 16, true).unwrap();
    assert_eq!(j.counters.settled_batches, 3);
    assert_eq!(j.counters.recovered_batches, 2);
    let sent = j.due(Instant::now(), Duration::ZERO);
    assert_eq!(sent, vec![batch_bytes(1, 3, 2), batch_bytes(1, 4, 2)]);
    assert_eq!(j.lowest_pending(1), Some(3));
    // The rest acknowledged: the segment and the watermark go.
    j.ack(&ack(1, 4)).unwrap();
    assert!(!segment_path(&dir, 0).exists());
    assert!(!dir.join(watermark::WATERMARK_FILE).exists());
    fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn an_unreadable_watermark_resends_everything_and_is_counted() {
    let dir = tmp("watermark-bad");
    let mut j = filled(&dir, 3);
    j.ack(&ack(1, 0)).unwrap();
    drop(j);
    fs::write(dir.join(watermark::WATERMARK_FILE), b"{not json").unwrap();
    let mut j = Journal::open(&dir, 1 << 20, 1 << 16, true).unwrap();
    assert_eq!(j.counters.unreadable_watermarks, 1);
    assert_eq!(j.counters.settled_batches, 0);
    assert_eq!(j.due(Instant::now(), Duration::ZERO).len(), 3);
    fs::remove_dir_all(&dir).unwrap();
}

/// `ack(run_id, hc)` as `learner` of `epoch` sends it, durable or not.
fn ack_from(learner: &str, epoch: u64, durable: bool, run_id: u64, hc: u64) -> Ack {
    Ack {
        learner_id: learner.into(),
        epoch,
        durable,
        ..ack(run_id, hc)
    }
}

#[test]
fn only_a_durable_ack_of_the_trusted_learners_newest_epoch_deletes_records() {
    let dir = tmp("trust");
    let mut j = filled(&dir, 10);
    // Not durable, or from another learner: nothing is freed, each is counted.
    j.ack(&ack_from("learner", 5, false, 1, 9)).unwrap();
    j.ack(&ack_from("intruder", 5, true, 1, 9)).unwrap();
    assert_eq!((j.unacked_batches(), j.counters.untrusted_acks), (10, 2));
    // The trusted learner's durable ack frees what it covers and pins epoch 5.
    j.ack(&ack_from("learner", 5, true, 1, 3)).unwrap();
    assert_eq!(j.unacked_batches(), 6);
    // A newer epoch (the learner lost its state) is adopted and counted...
    j.ack(&ack_from("learner", 8, true, 1, 5)).unwrap();
    assert_eq!((j.unacked_batches(), j.counters.epoch_changes), (4, 1));
    // ...and from then on the older one deletes nothing, across a restart too.
    j.ack(&ack_from("learner", 5, true, 1, 9)).unwrap();
    assert_eq!((j.unacked_batches(), j.counters.stale_epoch_acks), (4, 1));
    drop(j);
    let mut j = Journal::open(&dir, 1 << 20, 1 << 16, true).unwrap();
    assert_eq!(j.unacked_batches(), 4);
    j.ack(&ack_from("learner", 5, true, 1, 9)).unwrap();
    assert_eq!((j.unacked_batches(), j.counters.stale_epoch_acks), (4, 1));
    // Another trusted learner id is a different trust: its first durable ack is taken.
    j.trust_learner("learner-b");
    j.ack(&ack_from("learner", 8, true, 1, 9)).unwrap();
    assert_eq!(j.unacked_batches(), 4);
    j.ack(&ack_from("learner-b", 2, true, 1, 9)).unwrap();
    assert_eq!(j.unacked_batches(), 0);
    fs::remove_dir_all(&dir).unwrap();
}
