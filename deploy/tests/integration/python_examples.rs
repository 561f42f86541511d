//! The Python examples (`examples/python/`) with the official `eclipse-zenoh` package in the
//! venv `target/pyenv` (made by `bash deploy/test-deps.sh`): the decoder against Rust's
//! encoding of fixed messages, and the three scripts against a live cluster, each checked
//! against what the test's own Rust subscribers and the learner saw.

use crate::common;

use agents::model::{Displacement, Transition};
use common::Cluster;
use keyexprs::runtime::ChildProc;
use keyexprs::{
    decode, encode, from_json, BatchStamp, PackedTransitions, Policy, Role, Source,
    TransitionBatch, SCHEMA_VERSION,
};
use serde_json::Value;
use std::collections::{BTreeMap, HashSet};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// The venv's interpreter; fails (never skips) when the venv is missing.
fn python() -> PathBuf {
    let py = Path::new(env!("CARGO_MANIFEST_DIR")).join("../target/pyenv/bin/python");
    assert!(
        py.exists(),
        "{} is missing: run `bash deploy/test-deps.sh` to make the Python venv",
        py.display()
    );
    py
}

/// `examples/python/<name>.py`.
fn script(name: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join(format!("../examples/python/{name}.py"))
        .display()
        .to_string()
}

/// Starts `python args...` as child `name` (output in `dir/name.out`, `.log`).
fn spawn_py(dir: &Path, name: &str, args: &[String]) -> ChildProc {
    let env = [("PYTHONUNBUFFERED", "1"), ("PYTHONDONTWRITEBYTECODE", "1")];
    ChildProc::spawn_with_env(name, &python(), args, &env, dir).unwrap()
}

/// Runs `python args...` to its end (at most `limit`): its status, stdout and stderr.
fn run_py(dir: &Path, name: &str, args: &[String], limit: Duration) -> (bool, String, String) {
    let mut child = spawn_py(dir, name, args);
    let status = child.wait_or_kill(limit);
    let read = |ext: &str| std::fs::read_to_string(dir.join(format!("{name}.{ext}"))).unwrap();
    (
        status.is_some_and(|s| s.success()),
        read("out"),
        read("log"),
    )
}

fn strings(args: &[&str]) -> Vec<String> {
    args.iter().map(|s| s.to_string()).collect()
}

fn temp_dir(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("pyex-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn disp(forward_m: f32, lateral_m: f32, turn_rad: f32, wall: bool, off: bool) -> Displacement {
    Displacement {
        forward_m,
        lateral_m,
        turn_rad,
        wall_contact: wall,
        off_cell: off,
    }
}

/// Transitions that reach every field's edges: multi-byte states, `u16::MAX`, negative and
/// tiny rewards, displacements with each flag.
fn fixed_transitions() -> Vec<Transition> {
    let t = |state, action, outcome, reward, displacement| Transition {
        state,
        action,
        outcome,
        reward,
        displacement,
    };
    vec![
        t(70_000, u16::MAX, 26, -0.5, None),
        t(3, 8, 0, 1.0, Some(disp(0.2, -0.05, 0.3, true, false))),
        t(
            u32::MAX,
            0,
            1,
            -1e6,
            Some(disp(-9.9, 9.99, -3.1, false, true)),
        ),
        t(0, 127, 128, 1.5e-7, Some(disp(0.0, 0.0, 0.0, true, true))),
        t(255, 3, 4, 0.0, None),
    ]
}

/// The batch the fixed test encodes: varints of 1, 2, 3 and 10 bytes, the real source,
/// multi-byte UTF-8.
fn fixed_stamp() -> BatchStamp {
    BatchStamp {
        fleet: "flöte".into(),
        env_hash: u64::MAX - 1,
        source: Source::Real,
        worker_id: "pi-ü".into(),
        run_id: (1 << 63) | 12_345,
    }
}

/// A policy with 2-byte actions, 3-byte types, negative and huge values.
fn fixed_policy() -> Policy {
    let n = 300;
    Policy {
        schema_version: SCHEMA_VERSION,
        fleet: "flöte".into(),
        env_hash: 0x0123_4567_89ab_cdef,
        version: 1 << 40,
        agent: "sc_rmax".into(),
        actions: (0..n).map(|i| i as u16).collect(),
        values: (0..n).map(|i| (i as f64 - 150.0) * 1e5 / 7.0).collect(),
        knownness: (0..n).map(|i| i as f32 / 299.0).collect(),
        types: (0..n).map(|i| i as u32 * 250).collect(),
        n_types: 70_000,
        sim_transitions: 123_456_789,
        real_transitions: 0,
        issued_at_unix_ms: 1_765_000_000_123,
    }
}

/// Asserts that the Python tool failed on `path` with a one-line error saying `what`, not a
/// traceback.
fn assert_refused(ok: bool, err: &str, what: &str) {
    assert!(!ok, "a bad payload was accepted: {err}");
    assert!(err.contains(what), "expected {what:?} in: {err}");
    assert!(
        !err.contains("Traceback"),
        "a traceback instead of an error: {err}"
    );
}

#[test]
fn python_decoder_agrees_with_rust_on_fixed_messages() {
    let dir = temp_dir("fixed");
    let limit = Duration::from_secs(60);
    let ts = fixed_transitions();
    let stamp = fixed_stamp();
    let batch = stamp.batch(300, 128, 16_384, PackedTransitions::from_transitions(&ts));
    let bytes = encode(&batch).unwrap();
    let file = dir.join("batch.bin");
    std::fs::write(&file, &bytes).unwrap();
    let read = script("read_transitions");
    let decode_args = |f: &Path| {
        vec![
            read.clone(),
            "--decode-file".into(),
            f.display().to_string(),
        ]
    };
    let (ok, out, err) = run_py(&dir, "decode_batch", &decode_args(&file), limit);
    assert!(ok, "read_transitions --decode-file failed: {err}");
    let v: Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(v["schema_version"], SCHEMA_VERSION);
    assert_eq!(v["fleet"], "flöte");
    assert_eq!(v["env_hash"].as_u64(), Some(u64::MAX - 1));
    assert_eq!(v["source"], "real");
    assert_eq!(v["worker_id"], "pi-ü");
    assert_eq!(v["run_id"].as_u64(), Some((1 << 63) | 12_345));
    assert_eq!(v["seq"], 300);
    assert_eq!(v["low_water"], 128);
    assert_eq!(v["policy_version"], 16_384);
    assert_eq!(v["bad_flags"], Value::Null);
    let records = v["transitions"].as_array().unwrap();
    assert_eq!(records.len(), ts.len());
    for (r, t) in records.iter().zip(&ts) {
        let f32_of = |k: &str| r[k].as_f64().unwrap() as f32;
        assert_eq!(r["state"].as_u64(), Some(t.state as u64), "{r}");
        assert_eq!(r["action"].as_u64(), Some(t.action as u64), "{r}");
        assert_eq!(r["outcome"].as_u64(), Some(t.outcome as u64), "{r}");
        assert_eq!(f32_of("reward"), t.reward, "{r}");
        let d = t.displacement.unwrap_or_default();
        let flags = t.displacement.map_or(0, |d| {
            1 | (d.wall_contact as u64) << 1 | (d.off_cell as u64) << 2
        });
        assert_eq!(r["flags"].as_u64(), Some(flags), "{r}");
        assert_eq!(
            [f32_of("forward"), f32_of("lateral"), f32_of("turn")],
            d.components(),
            "{r}"
        );
    }
    // Rust decodes what it encoded to the same transitions (the reference of the above).
    let back: TransitionBatch = decode(&bytes).unwrap();
    assert_eq!(back.transitions.iter().collect::<Vec<_>>(), ts);

    // The policy, from its postcard bytes, equals the Rust value field by field.
    let p = fixed_policy();
    let pfile = dir.join("policy.bin");
    std::fs::write(&pfile, encode(&p).unwrap()).unwrap();
    let watch = script("watch_policy");
    let args = vec![watch, "--decode-file".into(), pfile.display().to_string()];
    let (ok, out, err) = run_py(&dir, "decode_policy", &args, limit);
    assert!(ok, "watch_policy --decode-file failed: {err}");
    let decoded: Policy = from_json(out.trim().as_bytes()).unwrap();
    assert_eq!(decoded, p);

    // Bad payloads: a clear error, exit 1, no traceback.
    let cut = dir.join("cut.bin");
    std::fs::write(&cut, &bytes[..bytes.len() - 3]).unwrap();
    let (ok, _, err) = run_py(&dir, "decode_cut", &decode_args(&cut), limit);
    assert_refused(ok, &err, "is not a schema-4 TransitionBatch: needs");
    let mut old = bytes.clone();
    old[0] = 3;
    let old_file = dir.join("old.bin");
    std::fs::write(&old_file, &old).unwrap();
    let (ok, _, err) = run_py(&dir, "decode_old", &decode_args(&old_file), limit);
    assert_refused(ok, &err, "schema version 3, expected 4");
    let mut padded = bytes.clone();
    padded.push(0);
    let padded_file = dir.join("padded.bin");
    std::fs::write(&padded_file, &padded).unwrap();
    let (ok, _, err) = run_py(&dir, "decode_padded", &decode_args(&padded_file), limit);
    assert_refused(ok, &err, "1 trailing bytes");
    let _ = std::fs::remove_dir_all(&dir);
}

/// The hex of the example in keyexprs/README.md is the encoding of the batch it describes.
#[test]
fn the_wire_format_example_is_exact() {
    let readme = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../keyexprs/README.md"),
    )
    .unwrap();
    let example = readme
        .split("### Example")
        .nth(1)
        .expect("no example in the README");
    let block = example
        .split("```text")
        .nth(1)
        .unwrap()
        .split("```")
        .next()
        .unwrap();
    let hex: Vec<u8> = block
        .lines()
        .flat_map(|l| l.split('#').next().unwrap().split_whitespace())
        .map(|b| u8::from_str_radix(b, 16).unwrap())
        .collect();
    let stamp = BatchStamp {
        fleet: "f".into(),
        env_hash: 0xdead_beef,
        source: Source::Sim,
        worker_id: "w".into(),
        run_id: 7,
    };
    let ts = [Transition::discrete(1, 2, 3, 0.5)];
    let batch = stamp.batch(1, 0, 3, PackedTransitions::from_transitions(&ts));
    assert_eq!(hex, encode(&batch).unwrap());
}

/// What the test's own Rust subscribers saw.
#[derive(Default)]
struct Seen {
    batch_ids: HashSet<(String, u64, u64)>,
    batches: u64,
    duplicates: u64,
    transitions: u64,
    sums: [u64; 3],
    reward: f64,
    policies: BTreeMap<u64, Policy>,
    /// Learner stats by `uptime_s * 1000` (truncated), as `to_tensorboard.py` steps them.
    stats: BTreeMap<u64, Value>,
}

impl Seen {
    fn batch(&mut self, payload: &[u8]) {
        let Ok(b) = decode::<TransitionBatch>(payload) else {
            return;
        };
        if !self
            .batch_ids
            .insert((b.worker_id.to_string(), b.run_id, b.seq))
        {
            self.duplicates += 1;
            return;
        }
        self.batches += 1;
        for t in b.transitions.iter() {
            self.transitions += 1;
            self.sums[0] += t.state as u64;
            self.sums[1] += t.action as u64;
            self.sums[2] += t.outcome as u64;
            self.reward += t.reward as f64;
        }
    }
}

/// The text map watch_policy.py draws of a grid policy: `A` + type where known, else `.`,
/// the top row `y = 15` first.
fn expected_map(p: &Policy, width: usize) -> Vec<String> {
    let cells: Vec<char> = p
        .types
        .iter()
        .zip(&p.knownness)
        .map(|(&t, &k)| {
            if k > 0.0 {
                (b'A' + t as u8) as char
            } else {
                '.'
            }
        })
        .collect();
    cells
        .chunks(width)
        .rev()
        .map(|row| row.iter().collect())
        .collect()
}

/// Waits (bounded) until every child printed its `ready:` line.
fn wait_ready(children: &[&ChildProc], dir: &Path, limit: Duration) {
    let deadline = Instant::now() + limit;
    for c in children {
        while !c.stdout_lines().iter().any(|l| l.starts_with("ready:")) {
            let log =
                std::fs::read_to_string(dir.join(format!("{}.log", c.name))).unwrap_or_default();
            assert!(
                Instant::now() < deadline,
                "{} never got ready: {log}",
                c.name
            );
            std::thread::sleep(Duration::from_millis(50));
        }
    }
}

/// Waits (bounded) for a Python child's successful exit; returns its stdout.
fn finished_py(c: &Cluster, child: &mut ChildProc, limit: Duration) -> String {
    let status = child.wait_or_kill(limit);
    let log =
        std::fs::read_to_string(c.dir.join(format!("{}.log", child.name))).unwrap_or_default();
    assert!(
        status.is_some_and(|s| s.success()),
        "{} failed ({status:?}): {log}",
        child.name
    );
    child.stdout_lines().join("\n")
}

const STATS_COUNT: usize = 20;

#[tokio::test(flavor = "multi_thread")]
async fn python_examples_follow_a_live_cluster() {
    python();
    let c = Cluster::new("pyex").await;
    let seen = Arc::new(Mutex::new(Seen::default()));
    let s = seen.clone();
    let _batches = c
        .session
        .declare_subscriber(c.keys.all_transitions())
        .callback(move |x| s.lock().unwrap().batch(&x.payload().to_bytes()))
        .await
        .unwrap();
    let s = seen.clone();
    let _policies = c
        .session
        .declare_subscriber(c.keys.policy())
        .callback(move |x| {
            if let Ok(p) = decode::<Policy>(&x.payload().to_bytes()) {
                s.lock().unwrap().policies.insert(p.version, p);
            }
        })
        .await
        .unwrap();
    let s = seen.clone();
    let _stats = c
        .session
        .declare_subscriber(c.keys.stats(Role::Learner, "learner").unwrap())
        .callback(move |x| {
            if let Ok(v) = serde_json::from_slice::<Value>(&x.payload().to_bytes()) {
                let ms = (v["uptime_s"].as_f64().unwrap_or(-1.0) * 1000.0) as u64;
                s.lock().unwrap().stats.insert(ms, v);
            }
        })
        .await
        .unwrap();

    let mut learner = c.learner("learner", &["--ephemeral"]);
    c.wait_alive(Role::Learner, "learner", Duration::from_secs(15))
        .await;
    let zenoh = |name: &str, extra: &[&str]| {
        let mut a = vec![script(name), "--connect".into(), c.endpoint.clone()];
        a.extend(strings(&["--fleet", &c.fleet, "--duration", "90"]));
        a.extend(strings(extra));
        a
    };
    let tb_dir = c.path("tb");
    let count = STATS_COUNT.to_string();
    let mut reader = spawn_py(
        &c.dir,
        "read_transitions",
        &zenoh("read_transitions", &["--json", "--idle", "5"]),
    );
    let mut watcher = spawn_py(
        &c.dir,
        "watch_policy",
        &zenoh("watch_policy", &["--count", "10"]),
    );
    let mut tb = spawn_py(
        &c.dir,
        "to_tensorboard",
        &zenoh(
            "to_tensorboard",
            &[
                "--count",
                &count,
                "--learner",
                "learner",
                "--logdir",
                &tb_dir,
            ],
        ),
    );
    wait_ready(&[&reader, &watcher, &tb], &c.dir, Duration::from_secs(30));
    // One malformed payload, which the reader and the learner each count and skip.
    let junk_key = c.keys.transitions(Source::Sim, "junk").unwrap();
    c.session.put(&junk_key, &b"\x04junk"[..]).await.unwrap();
    let mut w0 = c.worker("w0", 0, "1000", &["--duration", "3"]);
    let worker = c.finished(&mut w0, Duration::from_secs(40));

    let out = finished_py(&c, &mut reader, Duration::from_secs(60));
    let py: Value = serde_json::from_str(out.lines().last().unwrap()).unwrap();
    let watched = finished_py(&c, &mut watcher, Duration::from_secs(60));
    finished_py(&c, &mut tb, Duration::from_secs(60));
    // --once: the current policy from the JSON query, then exit.
    let once = zenoh("watch_policy", &["--once"]);
    let (ok, current, err) = run_py(&c.dir, "watch_once", &once, Duration::from_secs(60));
    assert!(ok, "watch_policy --once failed: {err}");
    let summary = c.summary(&mut learner);
    let seen = std::mem::take(&mut *seen.lock().unwrap());

    // read_transitions: every transition the learner folded, decoded once, with Rust's sums.
    let folded = summary["sim_transitions"].as_u64().unwrap();
    println!(
        "worker sent {} transitions; learner folded {folded}; Python decoded {} in {} batches \
         ({} resent), Rust {} in {}",
        worker["transitions"],
        py["transitions"],
        py["batches"],
        py["duplicates"],
        seen.transitions,
        seen.batches
    );
    assert!(folded > 1000, "the worker made too little data: {folded}");
    assert_eq!(worker["transitions"].as_u64(), Some(folded));
    assert_eq!(py["transitions"].as_u64(), Some(folded));
    assert_eq!(seen.transitions, folded);
    assert_eq!(py["batches"].as_u64(), Some(seen.batches));
    assert_eq!(py["per_worker"]["sim/w0"].as_u64(), Some(folded));
    assert_eq!(py["duplicates"].as_u64(), Some(seen.duplicates));
    for (i, k) in ["state", "action", "outcome"].iter().enumerate() {
        assert_eq!(py["sums"][k].as_u64(), Some(seen.sums[i]), "sum of {k}");
    }
    let reward = py["sums"]["reward"].as_f64().unwrap();
    assert!(
        (reward - seen.reward).abs() <= 1e-9 * seen.reward.abs().max(1.0),
        "{reward} vs {}",
        seen.reward
    );
    // The grid: 256 states, 4 actions, 5 outcomes, no displacement.
    assert!(py["max"]["state"].as_u64().unwrap() < 256);
    assert!(py["max"]["action"].as_u64().unwrap() < 4);
    assert!(py["max"]["outcome"].as_u64().unwrap() < 5);
    for k in ["has_displacement", "wall_contact", "off_cell"] {
        assert_eq!(py["flags"][k], 0, "{k}");
    }
    for k in ["forward", "lateral", "turn"] {
        assert_eq!(py["sums"][k].as_f64(), Some(0.0), "{k}");
    }
    assert_eq!(py["malformed"], 1);
    assert_eq!(summary["rejected"]["malformed"], 1);
    for k in ["wrong_schema", "wrong_fleet", "key_mismatch", "bad_flags"] {
        assert_eq!(py[k], 0, "{k}");
    }

    // watch_policy: 10 rising versions, each with the learner's known fraction and type map.
    let lines: Vec<&str> = watched.lines().collect();
    let mut versions = vec![];
    for (i, l) in lines.iter().enumerate() {
        let Some(rest) = l.strip_prefix("policy v") else {
            continue;
        };
        let words: Vec<&str> = rest.split_whitespace().collect();
        let version: u64 = words[0].parse().unwrap();
        let known: f64 = words[2].parse().unwrap();
        let p = seen
            .policies
            .get(&version)
            .unwrap_or_else(|| panic!("v{version} was never published"));
        assert!(
            (known - p.known_fraction()).abs() < 1e-6,
            "v{version}: {known} vs {}",
            p.known_fraction()
        );
        assert_eq!(words[4].parse::<u32>().unwrap(), p.n_types, "{l}");
        assert_eq!(words[8].parse::<u64>().unwrap(), p.sim_transitions, "{l}");
        let map: Vec<String> = lines[i + 1..i + 17].iter().map(|s| s.to_string()).collect();
        assert_eq!(map, expected_map(p, 16), "map of v{version}");
        versions.push((version, known, l.ends_with("(json)")));
    }
    println!("watch_policy printed {versions:?}");
    assert_eq!(versions.len(), 10, "{watched}");
    assert!(versions.windows(2).all(|w| w[0].0 < w[1].0), "{versions:?}");
    assert!(
        versions[1..].iter().all(|v| !v.2),
        "only the first may come from the query"
    );

    let newest = seen.policies.values().next_back().unwrap();
    let lines: Vec<&str> = current.lines().collect();
    let head = format!(
        "policy v{} known {:.6} ",
        newest.version,
        newest.known_fraction()
    );
    assert!(
        lines[0].starts_with(&head) && lines[0].ends_with("(json)"),
        "{current}"
    );
    assert_eq!(
        lines[1..],
        expected_map(newest, 16),
        "map of the current policy"
    );

    // to_tensorboard: an event file whose scalars are the learner's stats at the same steps.
    let dump = r#"
import json, sys
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
from tensorboard.util import tensor_util
ea = EventAccumulator(sys.argv[1], size_guidance={"tensors": 0})
ea.Reload()
out = {}
for tag in ea.Tags()["tensors"]:
    out[tag] = [[e.step, float(tensor_util.make_ndarray(e.tensor_proto))] for e in ea.Tensors(tag)]
    assert ea.SummaryMetadata(tag).plugin_data.plugin_name == "scalars", tag
print(json.dumps(out))
"#;
    let run = Path::new(&tb_dir).join("learner").display().to_string();
    let (ok, out, err) = run_py(
        &c.dir,
        "tb_read",
        &["-c".into(), dump.into(), run],
        Duration::from_secs(60),
    );
    assert!(ok, "reading the event file failed: {err}");
    let scalars: BTreeMap<String, Vec<(u64, f64)>> = serde_json::from_str(out.trim()).unwrap();
    let mut checked = 0;
    for tag in [
        "policy_version",
        "sim_transitions",
        "known_fraction",
        "transitions_per_s",
        "n_types",
        "batches",
        "uptime_s",
        "rejected/malformed",
    ] {
        let points = scalars
            .get(&format!("learner/{tag}"))
            .unwrap_or_else(|| panic!("no scalar {tag}"));
        assert_eq!(points.len(), STATS_COUNT, "{tag}");
        for &(step, value) in points {
            let stats = seen
                .stats
                .get(&step)
                .unwrap_or_else(|| panic!("no stats at step {step}"));
            let want = tag.split('/').fold(stats, |v, k| &v[k]).as_f64().unwrap();
            assert!(
                (value - want).abs() <= 1e-6 * want.abs().max(1.0),
                "{tag} at {step}: {value} vs {want}"
            );
            checked += 1;
        }
    }
    let sims = &scalars["learner/sim_transitions"];
    println!(
        "to_tensorboard: {checked} scalars checked, sim_transitions {:?}",
        sims
    );
    assert!(
        sims.iter().any(|&(_, v)| v > 0.0),
        "no stats while learning: {sims:?}"
    );
}
