//! `snakectl record` / `snakectl replay` with real processes: a recorded run replayed into a
//! fresh learner (directly and over Zenoh) reproduces its counts exactly; a crashed
//! recorder leaves a readable log; a log of another format version is refused.

mod common;

use common::{snakectl, Cluster};
use keyexprs::runtime::ChildProc;
use keyexprs::Role;
use learner::Checkpoint;
use std::path::Path;
use std::time::Duration;

/// The checkpoint at `path`, of a learner on the default grid.
fn checkpoint(path: &str) -> Checkpoint {
    let spec = *agents::envs::EnvArgs::default().spec().unwrap().ram.spec();
    Checkpoint::load_durable(Path::new(path), spec)
        .unwrap()
        .expect("checkpoint written")
}

/// The fields that must agree between the recorded learner and a replay.
fn counts(v: &serde_json::Value) -> serde_json::Value {
    serde_json::json!({
        "sim_transitions": v["sim_transitions"],
        "real_transitions": v["real_transitions"],
        "sim_count_total": v["sim_count_total"],
        "batches": v["batches"],
        "duplicates": v["duplicates"],
        "rejected": v["rejected"],
        "per_worker": v["per_worker"],
    })
}

#[tokio::test(flavor = "multi_thread")]
async fn a_replayed_recording_reproduces_the_recorded_counts_exactly() {
    let c = Cluster::new("rr").await;
    let (log, crashed_log) = (c.path("run.snakelog"), c.path("crashed.snakelog"));
    let mut rec = c.spawn("rec", &["record", &log], &[]);
    let mut rec2 = c.spawn("rec2", &["record", &crashed_log], &["--id", "rec2"]);
    c.wait_alive(Role::Watcher, "recorder", Duration::from_secs(10))
        .await;
    c.wait_alive(Role::Watcher, "rec2", Duration::from_secs(10))
        .await;
    let live_ckpt = c.path("live.ckpt");
    let (mut learner, mut w0, mut w1) = c
        .learning(&["--checkpoint", &live_ckpt], "1000", 8000)
        .await;
    rec2.kill(); // a recorder crash mid-run
    let _ = c.summary(&mut w0);
    let _ = c.summary(&mut w1);
    let live = c.summary(&mut learner);
    tokio::time::sleep(Duration::from_millis(300)).await;
    let recorded = c.summary(&mut rec);
    assert!(live["sim_transitions"].as_u64().unwrap() > 8000);
    assert!(recorded["policies"].as_u64().unwrap() > 0);

    // Directly into a fresh ingestor, written as a learner checkpoint.
    let fresh_ckpt = c.path("fresh.ckpt");
    let mut replay = ChildProc::spawn(
        "replay",
        snakectl(),
        &[
            "replay".into(),
            log.clone(),
            "--checkpoint".into(),
            fresh_ckpt.clone(),
        ],
        &c.dir,
    )
    .unwrap();
    let direct = c.finished(&mut replay, Duration::from_secs(30));
    assert_eq!(counts(&direct), counts(&live), "direct replay");
    assert_eq!(direct["recorded_batches"], recorded["batches"]);
    let (a, b) = (checkpoint(&live_ckpt), checkpoint(&fresh_ckpt));
    assert_eq!(a.ingest.sim, b.ingest.sim, "count tables differ");
    assert_eq!(a.ingest.real, b.ingest.real);
    assert!(b.version > 0 && b.version <= a.version);

    // Published to a fresh learner process.
    let pub_ckpt = c.path("published.ckpt");
    let mut fresh = c.learner("fresh", &["--checkpoint", &pub_ckpt]);
    c.wait_alive(Role::Learner, "fresh", Duration::from_secs(10))
        .await;
    let mut publisher = c.spawn("publish", &["replay", &log, "--publish"], &[]);
    let published = c.finished(&mut publisher, Duration::from_secs(40));
    assert_eq!(published["per_worker"], live["per_worker"]);
    let replayed = c.summary(&mut fresh);
    assert_eq!(counts(&replayed), counts(&live), "published replay");
    assert_eq!(checkpoint(&pub_ckpt).ingest.sim, a.ingest.sim);

    // The crashed recorder's log is a readable prefix.
    let mut replay2 = ChildProc::spawn(
        "replay2",
        snakectl(),
        &["replay".into(), crashed_log],
        &c.dir,
    )
    .unwrap();
    let prefix = c.finished(&mut replay2, Duration::from_secs(30));
    let n = prefix["recorded_batches"].as_u64().unwrap();
    assert!(n > 0, "nothing readable in the crashed log");
    assert!(prefix["sim_transitions"].as_u64() <= live["sim_transitions"].as_u64());
    println!(
        "recorded {} batches / {} policies; replay reproduced {} sim transitions; crashed log: {n} batches",
        recorded["batches"], recorded["policies"], direct["sim_transitions"]
    );
}

#[test]
fn a_log_of_another_format_version_is_refused_with_a_clear_message() {
    let dir = std::env::temp_dir().join(format!("snakelog-v-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("future.snakelog");
    let mut bytes = deploy::snakelog::MAGIC.to_vec();
    bytes.extend_from_slice(&2u16.to_le_bytes());
    bytes.extend_from_slice(&[0u8; 16]);
    std::fs::write(&path, &bytes).unwrap();
    let ckpt = dir.join("never.ckpt");
    let mut child = ChildProc::spawn(
        "replay",
        snakectl(),
        &[
            "replay".into(),
            path.display().to_string(),
            "--checkpoint".into(),
            ckpt.display().to_string(),
        ],
        &dir,
    )
    .unwrap();
    let status = child.wait_or_kill(Duration::from_secs(20)).unwrap();
    let err = std::fs::read_to_string(dir.join("replay.log")).unwrap();
    assert!(!status.success());
    assert!(
        err.contains("snakelog format version 2") && err.contains("reads version 1 only"),
        "{err}"
    );
    assert!(!ckpt.exists(), "a refused log still wrote a checkpoint");
    std::fs::remove_dir_all(&dir).unwrap();
}
