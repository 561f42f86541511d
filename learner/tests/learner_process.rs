//! The `learner` binary as a real process on 127.0.0.1, fed by a Zenoh session in the test:
//! bad batches, checkpoint and resume, and a plain-Zenoh JSON client.

use keyexprs::{Ack, FleetKeys, LearnerStats, PackedTransitions, Policy, Role, SCHEMA_VERSION, Source, TransitionBatch, decode, encode};
use keyexprs::runtime::ZenohArgs;
use agents::envs::EnvArgs;
use std::borrow::Cow;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use zenoh::Wait;

/// The learner process; SIGKILLed on drop if still running.
struct LearnerProc(Child);

impl LearnerProc {
    fn spawn(fleet: &str, endpoint: &str, checkpoint: Option<&Path>, out: &Path) -> Self {
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_learner"));
        cmd.args(["--fleet", fleet, "--connect", endpoint, "--mode", "client"])
            .args(["--publish-interval-ms", "50", "--ack-interval-ms", "100"])
            .args(["--stats-interval-ms", "100"])
            .stdout(std::fs::File::create(out).unwrap())
            .stderr(Stdio::null());
        if let Some(c) = checkpoint {
            cmd.arg("--checkpoint").arg(c);
        }
        LearnerProc(cmd.spawn().unwrap())
    }

    /// SIGTERM, bounded wait, and the summary line it printed.
    fn stop(mut self, out: &Path) -> serde_json::Value {
        // SAFETY: kill(2) with a pid we spawned.
        unsafe { libc::kill(self.0.id() as libc::pid_t, libc::SIGTERM) };
        let deadline = Instant::now() + Duration::from_secs(15);
        while self.0.try_wait().unwrap().is_none() {
            assert!(Instant::now() < deadline, "learner did not stop");
            std::thread::sleep(Duration::from_millis(20));
        }
        let text = std::fs::read_to_string(out).unwrap();
        serde_json::from_str(text.lines().last().expect("a summary line")).unwrap()
    }
}

impl Drop for LearnerProc {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// A router session the learner connects to, with the fleet's keys.
struct Rig {
    endpoint: String,
    fleet: String,
    keys: FleetKeys,
    session: zenoh::Session,
    dir: PathBuf,
    env_hash: u64,
}

impl Rig {
    async fn new(fleet: &str) -> Rig {
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port();
        let endpoint = format!("tcp/127.0.0.1:{port}");
        let session = ZenohArgs::router_on(fleet, &endpoint).open().await.unwrap();
        let dir = std::env::temp_dir().join(format!("learner-{fleet}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let spec = EnvArgs::default().spec().unwrap();
        Rig {
            endpoint,
            fleet: fleet.into(),
            keys: FleetKeys::new(fleet).unwrap(),
            session,
            dir,
            env_hash: spec.fingerprint(),
        }
    }

    /// Waits (bounded) for the learner's liveliness token: its subscriber is up then.
    async fn wait_alive(&self) {
        let deadline = Instant::now() + Duration::from_secs(15);
        loop {
            let replies = self
                .session
                .liveliness()
                .get(self.keys.alive(Role::Learner, "learner").unwrap())
                .timeout(Duration::from_millis(300))
                .await
                .unwrap();
            if replies.recv_async().await.is_ok() {
                return;
            }
            assert!(Instant::now() < deadline, "learner never came up");
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    }

    /// A good batch of `n` transitions drawn from the grid.
    fn batch(&self, run_id: u64, seq: u64, n: usize) -> TransitionBatch<'static> {
        let mut env = EnvArgs::default().instance(run_id * 1000 + seq).unwrap();
        let ts: Vec<_> = (0..n)
            .map(|i| env.step((i % 4) as u16).transition)
            .collect();
        TransitionBatch {
            schema_version: SCHEMA_VERSION,
            fleet: Cow::Owned(self.fleet.clone()),
            env_hash: self.env_hash,
            source: Source::Sim,
            worker_id: Cow::Borrowed("t0"),
            run_id,
            seq,
            low_water: 0,
            policy_version: 0,
            transitions: PackedTransitions::from_transitions(&ts),
        }
    }

    fn send(&self, payload: Vec<u8>) {
        let key = self.keys.transitions(Source::Sim, "t0").unwrap();
        self.session.put(key, payload).wait().unwrap();
    }

    /// Waits (bounded) for learner stats satisfying `ok`.
    async fn wait_stats(&self, ok: impl Fn(&LearnerStats) -> bool) -> LearnerStats {
        let sub = self
            .session
            .declare_subscriber(self.keys.stats(Role::Learner, "learner").unwrap())
            .await
            .unwrap();
        let deadline = Instant::now() + Duration::from_secs(15);
        let mut last = None;
        while Instant::now() < deadline {
            if let Ok(Ok(s)) =
                tokio::time::timeout(Duration::from_millis(500), sub.recv_async()).await
            {
                let st: LearnerStats = keyexprs::from_json(&s.payload().to_bytes()).unwrap();
                if ok(&st) {
                    return st;
                }
                last = Some(st);
            }
        }
        panic!("stats never matched; last {last:?}");
    }
}

#[tokio::test(flavor = "multi_thread")]
async fn each_bad_batch_kind_is_rejected_and_counted_while_learning_goes_on() {
    let rig = Rig::new("bad").await;
    let out = rig.dir.join("learner.out");
    let learner = LearnerProc::spawn("bad", &rig.endpoint, None, &out);
    rig.wait_alive().await;
    rig.send(encode(&rig.batch(1, 0, 100)).unwrap());
    let mut schema = rig.batch(1, 1, 100);
    schema.schema_version = SCHEMA_VERSION + 1;
    let mut hash = rig.batch(1, 1, 100);
    hash.env_hash ^= 1;
    let mut fleet = rig.batch(1, 1, 100);
    fleet.fleet = Cow::Borrowed("another-fleet");
    let mut truncated = encode(&rig.batch(1, 1, 100)).unwrap();
    truncated.truncate(truncated.len() - 5);
    for bad in [
        truncated,
        encode(&schema).unwrap(),
        encode(&hash).unwrap(),
        encode(&fleet).unwrap(),
    ] {
        rig.send(bad);
    }
    rig.send(encode(&rig.batch(1, 1, 100)).unwrap());
    let st = rig
        .wait_stats(|s| s.sim_transitions == 200 && s.rejected.total() == 4)
        .await;
    assert_eq!(
        (
            st.rejected.malformed,
            st.rejected.wrong_schema,
            st.rejected.wrong_env_hash,
            st.rejected.wrong_fleet
        ),
        (1, 1, 1, 1)
    );
    let st = rig.wait_stats(|s| s.policy_version >= 1).await;
    assert_eq!(st.batches, 2);
    let l = learner.stop(&out);
    assert_eq!(l["sim_count_total"].as_f64().unwrap(), 200.0);
    assert_eq!(l["rejected"]["invalid"], 0);
}

#[tokio::test(flavor = "multi_thread")]
async fn a_restarted_learner_resumes_versions_counts_and_dedup() {
    let rig = Rig::new("resume").await;
    let ckpt = rig.dir.join("learner.ckpt");
    let acks: Arc<Mutex<Vec<Ack>>> = Arc::default();
    let _ack_sub = {
        let acks = acks.clone();
        rig.session
            .declare_subscriber(rig.keys.ack("t0").unwrap())
            .callback(move |s| {
                acks.lock()
                    .unwrap()
                    .push(decode(&s.payload().to_bytes()).unwrap())
            })
            .await
            .unwrap()
    };
    let out1 = rig.dir.join("first.out");
    let first = LearnerProc::spawn("resume", &rig.endpoint, Some(&ckpt), &out1);
    rig.wait_alive().await;
    for seq in 0..5 {
        rig.send(encode(&rig.batch(7, seq, 200)).unwrap());
    }
    rig.wait_stats(|s| s.sim_transitions == 1000 && s.policy_version >= 1)
        .await;
    let deadline = Instant::now() + Duration::from_secs(5);
    while !acks
        .lock()
        .unwrap()
        .iter()
        .any(|a| a.runs.iter().any(|r| r.highest_contiguous_seq == 4))
    {
        assert!(Instant::now() < deadline, "no ack of seq 4");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let s1 = first.stop(&out1);
    let v1 = s1["policy_version"].as_u64().unwrap();
    assert!(v1 >= 1);
    assert_eq!(s1["sim_transitions"], 1000);

    let out2 = rig.dir.join("second.out");
    let second = LearnerProc::spawn("resume", &rig.endpoint, Some(&ckpt), &out2);
    rig.wait_alive().await;
    // The resumed learner plans at once: version v1 + 1, resting on the same 1000 transitions.
    let deadline = Instant::now() + Duration::from_secs(10);
    let resumed = loop {
        let replies = rig
            .session
            .get(rig.keys.policy_latest())
            .timeout(Duration::from_millis(500))
            .await
            .unwrap();
        if let Ok(r) = replies.recv_async().await {
            if let Ok(s) = r.result() {
                break decode::<Policy>(&s.payload().to_bytes()).unwrap();
            }
        }
        assert!(Instant::now() < deadline, "no policy after the restart");
        tokio::time::sleep(Duration::from_millis(50)).await;
    };
    assert_eq!(resumed.version, v1 + 1);
    assert_eq!(resumed.sim_transitions, 1000);
    // A resend of an old batch is a duplicate; a new one is folded.
    rig.send(encode(&rig.batch(7, 2, 200)).unwrap());
    rig.send(encode(&rig.batch(7, 5, 200)).unwrap());
    let st = rig
        .wait_stats(|s| s.sim_transitions == 1200 && s.duplicates == 1)
        .await;
    assert!(st.policy_version > v1);
    let s2 = second.stop(&out2);
    assert_eq!(s2["sim_count_total"].as_f64().unwrap(), 1200.0);
    assert_eq!(s2["per_worker"]["t0"], 1200);
}

/// Reads the JSON policy and stats the way a client in another language would: the zenoh
/// API, the documented key strings and a JSON parser, nothing from this workspace.
async fn read_json_policy_plain(
    session: &zenoh::Session,
    fleet: &str,
) -> Option<serde_json::Value> {
    let replies = session
        .get(format!("snake/{fleet}/v1/policy/latest?format=json"))
        .timeout(Duration::from_millis(500))
        .await
        .ok()?;
    let reply = replies.recv_async().await.ok()?;
    let sample = reply.result().ok()?;
    assert!(sample
        .encoding()
        .to_string()
        .starts_with("application/json"));
    serde_json::from_slice(&sample.payload().to_bytes()).ok()
}

#[tokio::test(flavor = "multi_thread")]
async fn a_plain_zenoh_client_reads_the_json_policy_and_stats() {
    let rig = Rig::new("json").await;
    let out = rig.dir.join("learner.out");
    let learner = LearnerProc::spawn("json", &rig.endpoint, None, &out);
    rig.wait_alive().await;
    rig.send(encode(&rig.batch(3, 0, 500)).unwrap());
    let deadline = Instant::now() + Duration::from_secs(10);
    let policy = loop {
        if let Some(p) = read_json_policy_plain(&rig.session, "json").await {
            break p;
        }
        assert!(Instant::now() < deadline, "no JSON policy");
        tokio::time::sleep(Duration::from_millis(50)).await;
    };
    assert!(policy["version"].as_u64().unwrap() >= 1);
    assert_eq!(policy["fleet"], "json");
    assert_eq!(policy["sim_transitions"], 500);
    for field in ["actions", "values", "knownness", "types"] {
        assert_eq!(policy[field].as_array().unwrap().len(), 256, "{field}");
    }
    let stats = rig
        .session
        .declare_subscriber("snake/json/v1/stats/learner/learner")
        .await
        .unwrap();
    let s = tokio::time::timeout(Duration::from_secs(5), stats.recv_async())
        .await
        .unwrap()
        .unwrap();
    let v: serde_json::Value = serde_json::from_slice(&s.payload().to_bytes()).unwrap();
    assert_eq!(v["sim_transitions"], 500);
    learner.stop(&out);
}
