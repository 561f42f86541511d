//! The fault suite, bounded: one round of every fault kind (`snakectl faults --duration 1`)
//! against real processes must report no acknowledged data lost, nothing counted twice, no
//! journaled real transition lost, no learner panic, no hostile transition folded, no move
//! while the e-stop was latched, and every fault recovered. (`deploy/faults/run.sh SECONDS`
//! runs it longer; `tests/faults_can_fail.rs` shows that each figure can fail.)

use crate::common;

use deploy::faults::Fault;
use std::time::Duration;

#[test]
fn the_fault_suite_loses_nothing_acknowledged_or_journaled_and_counts_nothing_twice() {
    let dir = std::env::temp_dir().join(format!("faults-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let args = ["--duration", "1", "--seed", "3"];
    let (status, out, r) = common::fault_suite(&dir, &args, &[], Duration::from_secs(420));
    println!("{out}");
    for zero in [
        "acked_lost",
        "counted_twice",
        "real_lost",
        "learner_panics",
        "hostile_folded",
        "estop_violations",
        "unrecovered",
    ] {
        assert_eq!(r[zero], 0, "{zero}: {out}");
    }
    assert!(status.is_some_and(|s| s.success()), "{out}");
    assert!(r["acked_transitions"].as_u64().unwrap() > 0);
    for fault in Fault::ALL {
        let k = &r["recovery"][fault.name()];
        let count = k["count"].as_u64().unwrap_or(0);
        assert!(count >= 1, "{} never injected: {out}", fault.name());
        assert_eq!(
            k["recovered"].as_u64(),
            Some(count),
            "{}: {out}",
            fault.name()
        );
    }
    // The robot made real transitions, every one of them reached the model, and the
    // bridge was restarted on its journal at least once.
    let journaled = r["real_journaled"].as_u64().unwrap();
    assert!(journaled >= 5, "too few real transitions: {out}");
    assert_eq!(r["real_final"].as_u64(), Some(journaled), "{out}");
    assert!(r["bridge_runs"].as_u64().unwrap() >= 2, "{out}");
    assert_eq!(r["real_unacked_at_exit"], 0, "the bridge's drain: {out}");
    assert!(
        r["real_from_journal"].as_u64().unwrap() > 0,
        "no transition was delivered from a killed bridge's journal: {out}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
