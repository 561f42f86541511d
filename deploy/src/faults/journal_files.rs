//! An independent, read-only reader of the robot bridge's journal files, written from the
//! format the journal documents (`robot_bridge::journal`, "Layout") and sharing none of
//! its code: segment files `<id:016x>.seg`, each the header `SNKJ` + format (u32 LE), then
//! records `len: u32 LE | crc32(payload): u32 LE | payload`, the payload an encoded
//! `TransitionBatch`.
//!
//! The bridge's own `Journal::open` repairs what it opens (it cuts torn tails and moves what
//! it cannot read to `quarantine/`), so the suite must not use it to check the journal: a
//! bridge that lost records on open would also hide the loss from such a check. This
//! reader changes nothing on disk. It takes every record with a matching CRC that decodes
//! (settled or not: each was journaled), stops a segment at a record cut short (a torn
//! tail, never published) and counts what it could not read.

use keyexprs::{decode, upgrade_batch, TransitionBatch};
use std::collections::HashMap;
use std::path::Path;

/// The segment header's magic.
const MAGIC: &[u8; 4] = b"SNKJ";
/// Bytes of the segment header and of a record header.
const HEADER: usize = 8;

/// What the journal's files hold.
#[derive(Debug, Default)]
pub(super) struct JournalFiles {
    /// Transitions of each record, by the batch's `(run, seq)`.
    pub records: HashMap<(u64, u64), u64>,
    /// Records with a bad CRC or a payload that does not decode, and segments with a
    /// foreign header.
    pub unreadable: u64,
}

/// Reads every segment in `dir` (none if there is no such directory).
pub(super) fn read(dir: &Path) -> anyhow::Result<JournalFiles> {
    let mut out = JournalFiles::default();
    let entries = match std::fs::read_dir(dir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(out),
        Err(e) => return Err(e.into()),
    };
    for entry in entries {
        let path = entry?.path();
        if path.extension().is_some_and(|x| x == "seg") {
            read_segment(&std::fs::read(&path)?, &mut out);
        }
    }
    Ok(out)
}

fn read_segment(data: &[u8], out: &mut JournalFiles) {
    let format = robot_bridge::journal::JOURNAL_FORMAT.to_le_bytes();
    if data.len() < HEADER {
        return; // a header the crash cut short: nothing was journaled in it
    }
    if &data[..4] != MAGIC || data[4..HEADER] != format {
        out.unreadable += 1;
        return;
    }
    let mut at = HEADER;
    while data.len() >= at + HEADER {
        let word = |i: usize| u32::from_le_bytes(data[i..i + 4].try_into().expect("4 bytes"));
        let (len, crc) = (word(at) as usize, word(at + 4));
        let Some(payload) = data.get(at + HEADER..at + HEADER + len) else {
            return; // a torn tail
        };
        at += HEADER + len;
        let batch = upgrade_batch(payload)
            .ok()
            .filter(|_| crc32fast::hash(payload) == crc)
            .and_then(|p| decode::<TransitionBatch>(&p).ok().map(|b| b.into_owned()));
        match batch {
            Some(b) => {
                out.records
                    .insert((b.run_id, b.seq), b.transitions.len() as u64);
            }
            None => out.unreadable += 1,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use keyexprs::{encode, BatchStamp, PackedTransitions, Source};

    fn record(run: u64, seq: u64, n: usize) -> Vec<u8> {
        let stamp = BatchStamp {
            fleet: "f".into(),
            env_hash: 1,
            source: Source::Real,
            worker_id: "pi".into(),
            run_id: run,
        };
        let t = agents::model::Transition {
            state: 1,
            action: 0,
            outcome: 0,
            reward: 0.0,
            displacement: None,
        };
        let ts = vec![t; n];
        encode(&stamp.batch(seq, seq, 0, PackedTransitions::from_transitions(&ts))).unwrap()
    }

    #[test]
    fn reads_what_the_bridge_journaled_and_leaves_the_files_alone() {
        let dir = std::env::temp_dir().join(format!("journal-files-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let mut j = robot_bridge::journal::Journal::open(&dir, 1 << 20, 512, false).unwrap();
        for seq in 0..40 {
            let p = record(5, seq, 1 + seq as usize % 3);
            j.append(5, seq, 1 + seq % 3, &p).unwrap();
        }
        drop(j);
        let mut segments: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.extension().is_some_and(|x| x == "seg"))
            .collect();
        segments.sort();
        assert!(segments.len() > 1, "the test wants several segments");
        // A torn tail on the newest segment, a flipped byte in the oldest.
        let last = segments.last().unwrap();
        let mut tail = std::fs::read(last).unwrap();
        tail.extend_from_slice(&[9, 0, 0, 0, 1, 2]);
        std::fs::write(last, &tail).unwrap();
        let mut first = std::fs::read(&segments[0]).unwrap();
        first[HEADER + HEADER + 2] ^= 0xff;
        std::fs::write(&segments[0], &first).unwrap();

        let files = read(&dir).unwrap();
        assert_eq!(files.unreadable, 1);
        assert_eq!(files.records.len(), 39);
        assert!(!files.records.contains_key(&(5, 0)));
        assert_eq!(files.records[&(5, 4)], 2);
        // Nothing was repaired: the torn tail and the damaged record are still there.
        assert_eq!(std::fs::read(last).unwrap(), tail);
        assert_eq!(std::fs::read(&segments[0]).unwrap(), first);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
