//! The fault suite, bounded: `snakectl faults --duration 20` against real processes must
//! report no acknowledged data lost, nothing counted twice, no learner panic and every
//! fault recovered. (`deploy/faults/run.sh SECONDS` runs it longer.)

use deploy::children::ChildProc;
use std::path::Path;
use std::time::Duration;

#[test]
fn the_fault_suite_loses_nothing_acknowledged_and_counts_nothing_twice() {
    let dir = std::env::temp_dir().join(format!("faults-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let report = dir.join("report.json");
    let args: Vec<String> = ["faults", "--duration", "20", "--seed", "3", "--dir"]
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
    let status = suite.wait_or_kill(Duration::from_secs(150));
    let out = std::fs::read_to_string(dir.join("suite.out")).unwrap_or_default();
    let r: serde_json::Value = serde_json::from_slice(&std::fs::read(&report).unwrap()).unwrap();
    println!("{out}");
    for zero in [
        "acked_lost",
        "counted_twice",
        "learner_panics",
        "hostile_folded",
        "unrecovered",
    ] {
        assert_eq!(r[zero], 0, "{zero}: {out}");
    }
    assert!(status.is_some_and(|s| s.success()), "{out}");
    assert!(r["acked_transitions"].as_u64().unwrap() > 0);
    let kinds = r["recovery"].as_object().unwrap();
    let injected: u64 = kinds.values().map(|k| k["count"].as_u64().unwrap()).sum();
    assert!(injected >= 5, "too few faults: {out}");
    std::fs::remove_dir_all(&dir).unwrap();
}
