//! `snakectl record` / `snakectl replay` with real processes: an MCAP recording replayed into
//! a fresh learner (directly and over Zenoh) reproduces its counts exactly; a SIGKILLed
//! recorder leaves a file that replay and the Python `mcap` package read up to its last
//! complete chunk, with the counts the recorder reported; a non-MCAP file, another schema
//! version or env hash are refused with a clear message; `render --recording` draws a
//! recording's newest policy with the sim config stored in it.

use crate::common;

use agents::envs::{EnvArgs, EnvKind};
use common::{snake_policy, snakectl, Cluster};
use deploy::recording::{ChannelKind, RecordingMeta, RecordingWriter};
use keyexprs::runtime::ChildProc;
use keyexprs::Role;
use learner::Checkpoint;
use std::path::{Path, PathBuf};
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

/// The venv's Python with the `mcap` package (deploy/test-deps.sh makes it); fails, never
/// skips, without it.
fn python() -> PathBuf {
    let py = Path::new(env!("CARGO_MANIFEST_DIR")).join("../target/pyenv/bin/python");
    let ok = std::process::Command::new(&py)
        .args(["-c", "import mcap"])
        .output()
        .is_ok_and(|o| o.status.success());
    assert!(
        ok,
        "{} cannot import mcap: run `bash deploy/test-deps.sh` first (it makes the venv)",
        py.display()
    );
    py
}

/// What the Python `mcap` package reads in `file` (deploy/tests/mcap_count.py).
fn python_counts(dir: &Path, name: &str, file: &str) -> serde_json::Value {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/mcap_count.py");
    let mut child = ChildProc::spawn(
        name,
        &python(),
        &[script.display().to_string(), file.to_owned()],
        dir,
    )
    .unwrap();
    let status = child.wait_or_kill(Duration::from_secs(60));
    let err = std::fs::read_to_string(dir.join(format!("{name}.log"))).unwrap_or_default();
    assert!(
        status.is_some_and(|s| s.success()),
        "mcap_count.py {file}: {err}"
    );
    child
        .last_json_line(|v| v.get("per_channel").is_some())
        .unwrap_or_else(|| panic!("mcap_count.py printed nothing: {err}"))
}

/// The `"event":"chunk"` lines of a recorder run with `--report-chunks`.
fn chunk_lines(rec: &ChildProc) -> Vec<serde_json::Value> {
    rec.stdout_lines()
        .iter()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .filter(|v| v["event"] == "chunk")
        .collect()
}

#[tokio::test(flavor = "multi_thread")]
async fn a_replayed_recording_reproduces_the_recorded_counts_exactly() {
    let c = Cluster::new("rr").await;
    let (log, crashed_log) = (c.path("run.mcap"), c.path("crashed.mcap"));
    let mut rec = c.spawn("rec", &["record", &log], &[]);
    let mut rec2 = c.spawn(
        "rec2",
        &["record", &crashed_log],
        &["--id", "rec2", "--report-chunks"],
    );
    c.wait_alive(Role::Watcher, "recorder", Duration::from_secs(10))
        .await;
    c.wait_alive(Role::Watcher, "rec2", Duration::from_secs(10))
        .await;
    let live_ckpt = c.path("live.ckpt");
    let (mut learner, mut w0, mut w1) = c
        .learning(&["--checkpoint", &live_ckpt], "1000", 8000)
        .await;
    rec2.kill(); // a recorder crash mid-run: SIGKILL while batches, policies and stats flow
    let _ = c.summary(&mut w0);
    let _ = c.summary(&mut w1);
    let live = c.summary(&mut learner);
    tokio::time::sleep(Duration::from_millis(300)).await;
    let recorded = c.summary(&mut rec);
    assert!(live["sim_transitions"].as_u64().unwrap() > 8000);
    assert!(recorded["policies"].as_u64().unwrap() > 0);
    assert!(recorded["stats"].as_u64().unwrap() > 0);
    assert_eq!(recorded["env_mismatch"], 0);
    assert_eq!(recorded["undecodable"], 0);
    let per_channel = recorded["per_channel"].as_object().unwrap();
    let policy_topic = c.keys.policy();
    let json_topic = format!("{policy_topic}?format=json");
    assert_eq!(per_channel[&policy_topic], recorded["policies"]);
    assert_eq!(per_channel[&json_topic], recorded["policies"]);

    // The Python mcap package reads the finished recording: the recorder's counts, per
    // channel, by a linear read, by the summary's statistics and through the chunk indexes.
    let py = python_counts(&c.dir, "py-run", &log);
    assert_eq!(py["complete"], true, "{py}");
    assert_eq!(
        py["per_channel"], recorded["per_channel"],
        "python vs recorder"
    );
    assert_eq!(py["summary_per_channel"], recorded["per_channel"]);
    assert_eq!(py["indexed_per_channel"], recorded["per_channel"]);
    assert_eq!(py["chunks"], recorded["chunks"]);
    assert_eq!(py["profile"], "snake-rl");
    let meta = &py["metadata"]["snake-rl"];
    let env_hash = EnvArgs::default().spec().unwrap().fingerprint();
    assert_eq!(meta["env_hash"], format!("{env_hash:#018x}"));
    assert_eq!(meta["fleet"], "rr");

    // Directly into a fresh ingestor, written as a learner checkpoint; no env options.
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
    assert_eq!(direct["per_channel"], recorded["per_channel"]);
    assert_eq!(direct["torn"], false);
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

    // The SIGKILLed recorder's file: no footer; replay and Python read the same complete
    // chunks, and hold exactly what the recorder said the file held with that many chunks.
    let mut replay2 = ChildProc::spawn(
        "replay2",
        snakectl(),
        &["replay".into(), crashed_log.clone()],
        &c.dir,
    )
    .unwrap();
    let prefix = c.finished(&mut replay2, Duration::from_secs(30));
    assert_eq!(
        prefix["torn"], true,
        "a killed recorder's file has no footer"
    );
    let chunks = prefix["chunks"].as_u64().unwrap();
    let n = prefix["recorded_batches"].as_u64().unwrap();
    assert!(chunks > 0 && n > 0, "nothing readable in the crashed log");
    assert!(prefix["sim_transitions"].as_u64() <= live["sim_transitions"].as_u64());
    let py2 = python_counts(&c.dir, "py-crashed", &crashed_log);
    assert_eq!(py2["complete"], false, "{py2}");
    assert_eq!(py2["chunks"], chunks, "python vs replay: complete chunks");
    assert_eq!(
        py2["per_channel"], prefix["per_channel"],
        "python vs replay"
    );
    let lines = chunk_lines(&rec2);
    let said = lines
        .iter()
        .find(|l| l["chunks"] == chunks)
        .unwrap_or_else(|| panic!("rec2 never reported chunk {chunks}: {lines:?}"));
    assert_eq!(
        py2["per_channel"], said["per_channel"],
        "python vs recorder"
    );
    let last = lines.last().unwrap()["chunks"].as_u64().unwrap();
    assert!(
        last == chunks || last == chunks + 1,
        "the recorder reported {last} chunks, the file holds {chunks} complete ones"
    );
    println!(
        "recorded {} messages ({} batches, {} policies, {} stats) in {} chunks, {} bytes; \
         replay reproduced {} sim transitions; SIGKILLed recording: {} messages in {chunks} \
         complete chunks (python {}, last report {last} chunks, torn: {})",
        recorded["messages"],
        recorded["batches"],
        recorded["policies"],
        recorded["stats"],
        recorded["chunks"],
        recorded["bytes"],
        direct["sim_transitions"],
        prefix["messages"],
        py2["messages"],
        py2["torn"],
    );
}

/// A temp dir for the tests without a cluster.
fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("rec-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A finished recording at `path` of `meta` holding the constant snake policies `versions`.
fn write_recording(path: &Path, meta: &RecordingMeta, versions: &[u64]) {
    let mut w = RecordingWriter::create(path, meta, false).unwrap();
    let key = keyexprs::FleetKeys::new(&meta.fleet).unwrap().policy();
    for &v in versions {
        let p = keyexprs::encode(&snake_policy(&meta.fleet, v)).unwrap();
        w.write(ChannelKind::Policy, &key, v, &p).unwrap();
    }
    w.finish().unwrap();
}

/// Runs `snakectl ARGS` in `dir`, expecting a clean failure: its stderr.
fn refused(dir: &Path, name: &str, args: &[String]) -> String {
    let mut child = ChildProc::spawn(name, snakectl(), args, dir).unwrap();
    let status = child.wait_or_kill(Duration::from_secs(20)).unwrap();
    let err = std::fs::read_to_string(dir.join(format!("{name}.log"))).unwrap();
    assert!(!status.success(), "{name} succeeded: {err}");
    assert_ne!(status.code(), Some(101), "{name} panicked: {err}");
    assert!(!err.contains("panicked"), "{name} panicked: {err}");
    err
}

#[test]
fn a_non_mcap_file_or_another_schema_or_env_hash_is_refused_with_a_clear_message() {
    let dir = temp_dir("refused");
    let ckpt = dir.join("never.ckpt").display().to_string();
    let replay = |name: &str, file: &Path| {
        let args = [
            "replay".to_owned(),
            file.display().to_string(),
            "--checkpoint".to_owned(),
            ckpt.clone(),
        ];
        refused(&dir, name, &args)
    };
    // A .snakelog of the previous snakectl.
    let old = dir.join("old.snakelog");
    std::fs::write(&old, b"SNAKELOG\x01\x00\x10\x00\x00\x00 some old frames").unwrap();
    let err = replay("old", &old);
    assert!(
        err.contains("not an MCAP file") && err.contains(".snakelog"),
        "{err}"
    );

    let good = RecordingMeta::new("f", &EnvArgs::default(), 0).unwrap();
    let schema3 = dir.join("schema3.mcap");
    let meta = RecordingMeta {
        schema_version: 3,
        ..good.clone()
    };
    write_recording(&schema3, &meta, &[1]);
    let err = replay("schema3", &schema3);
    assert!(
        err.contains("wire schema version 3")
            && err.contains(&format!("reads version {} only", keyexprs::SCHEMA_VERSION)),
        "{err}"
    );

    let other_env = dir.join("other-env.mcap");
    let meta = RecordingMeta {
        env_hash: good.env_hash ^ 1,
        ..good
    };
    write_recording(&other_env, &meta, &[1]);
    let err = replay("other-env", &other_env);
    assert!(err.contains("env hash mismatch"), "{err}");
    assert!(
        !Path::new(&ckpt).exists(),
        "a refused recording wrote a checkpoint"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn render_draws_a_recordings_newest_policy_with_the_sim_config_stored_in_it() {
    let dir = temp_dir("render");
    let snake = EnvArgs {
        env: EnvKind::Snake,
        ..EnvArgs::default()
    };
    let file = dir.join("snake.mcap");
    write_recording(
        &file,
        &RecordingMeta::new("f", &snake, 0).unwrap(),
        &[3, 7, 5],
    );
    let svg = dir.join("types.svg").display().to_string();
    let args = [
        "render".to_owned(),
        "--recording".to_owned(),
        file.display().to_string(),
        "--out".to_owned(),
        svg.clone(),
        "--json".to_owned(),
    ];
    let mut child = ChildProc::spawn("render", snakectl(), &args, &dir).unwrap();
    let status = child.wait_or_kill(Duration::from_secs(20));
    let err = std::fs::read_to_string(dir.join("render.log")).unwrap();
    assert!(status.is_some_and(|s| s.success()), "{err}");
    let drawn = child
        .last_json_line(|v| v.get("version").is_some())
        .unwrap();
    assert_eq!(drawn["version"], 7, "the newest policy");
    assert_eq!(drawn["cells"], 64);
    assert!(std::fs::read_to_string(&svg).unwrap().contains("<svg"));

    let grid = dir.join("grid.mcap");
    let meta = RecordingMeta::new("f", &EnvArgs::default(), 0).unwrap();
    write_recording(&grid, &meta, &[1]);
    let mut args = args.to_vec();
    args[2] = grid.display().to_string();
    let err = refused(&dir, "render-grid", &args);
    assert!(err.contains("env grid") && err.contains("snake"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}
