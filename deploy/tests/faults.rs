//! The fault suite, bounded: `snakectl faults --duration 35` against real processes (a
//! round at least of every fault: SIGKILLs of the learner, a worker, the robot bridge (also
//! while cut off) and the edge router, a cut of the bridge's link, a flood) must report no
//! acknowledged data lost, nothing counted twice, no journaled real transition lost, no
//! learner panic and every fault recovered. (`deploy/faults/run.sh SECONDS` runs it longer.)

use deploy::faults::Fault;
use keyexprs::runtime::ChildProc;
use std::path::Path;
use std::time::Duration;

#[test]
fn the_fault_suite_loses_nothing_acknowledged_or_journaled_and_counts_nothing_twice() {
    let dir = std::env::temp_dir().join(format!("faults-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let report = dir.join("report.json");
    let args: Vec<String> = ["faults", "--duration", "35", "--seed", "3", "--dir"]
        .iter()
        .map(|s| s.to_string())
        .chain([
            dir.join("nodes").display().to_string(),
            "--json".into(),
            report.display().to_string(),
        ])
        .collect();
    let mut suite = ChildProc::spawn(
        "suite",
        Path::new(env!("CARGO_BIN_EXE_snakectl")),
        &args,
        &dir,
    )
    .unwrap();
    let status = suite.wait_or_kill(Duration::from_secs(200));
    let out = std::fs::read_to_string(dir.join("suite.out")).unwrap_or_default();
    let r: serde_json::Value = serde_json::from_slice(&std::fs::read(&report).unwrap()).unwrap();
    println!("{out}");
    for zero in [
        "acked_lost",
        "counted_twice",
        "real_lost",
        "learner_panics",
        "hostile_folded",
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
