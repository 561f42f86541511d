//! The `learner` binary as a real process on 127.0.0.1, fed by a Zenoh session in the test:
//! bad batches, checkpoint and resume, and a plain-Zenoh JSON client.

use agents::envs::{EnvArgs, Environment, GridWorld};
use keyexprs::runtime::{free_port, ChildProc, ZenohArgs};
use keyexprs::{
    decode, encode, Ack, BatchStamp, FleetKeys, LearnerStats, PackedTransitions, Policy, Role,
    Source, TransitionBatch, SCHEMA_VERSION,
};
use std::borrow::Cow;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use zenoh::Wait;

/// SIGTERM, bounded wait, and the summary line the learner printed.
fn stop(mut learner: ChildProc) -> serde_json::Value {
    let status = learner.stop(Duration::from_secs(15));
    assert!(status.is_some(), "learner did not stop");
    let lines = learner.stdout_lines();
    serde_json::from_str(lines.last().expect("a summary line")).unwrap()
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
        let endpoint = format!("tcp/127.0.0.1:{}", free_port().unwrap());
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

    /// The learner process (resuming from `checkpoint` if given), connected to this rig;
    /// its stdout goes to `<dir>/<name>.out`, its stderr to `<dir>/<name>.log`.
    fn spawn_learner(&self, name: &str, checkpoint: Option<&Path>) -> ChildProc {
        self.spawn_learner_with(name, checkpoint, &[], &[])
    }

    /// [`Rig::spawn_learner`] with `extra` arguments, and `env` added to the learner's
    /// environment.
    fn spawn_learner_with(
        &self,
        name: &str,
        checkpoint: Option<&Path>,
        extra: &[&str],
        env: &[(&str, &str)],
    ) -> ChildProc {
        let mut args = ZenohArgs::client_of(&self.fleet, &self.endpoint).to_cli();
        args.extend(
            [
                "--publish-interval-ms",
                "50",
                "--ack-interval-ms",
                "100",
                "--stats-interval-ms",
                "100",
            ]
            .map(str::to_owned),
        );
        if let Some(c) = checkpoint {
            args.push("--checkpoint".to_owned());
            args.push(c.display().to_string());
        }
        args.extend(extra.iter().map(|a| a.to_string()));
        let exe = Path::new(env!("CARGO_BIN_EXE_learner"));
        // The default state directory lies in the rig's own directory.
        let state = self.dir.join("xdg-state").display().to_string();
        let mut env = env.to_vec();
        env.push(("XDG_STATE_HOME", &state));
        ChildProc::spawn_with_env(name, exe, &args, &env, &self.dir).unwrap()
    }

    /// A rig with a learner (no checkpoint) up.
    async fn with_learner(fleet: &str) -> (Rig, ChildProc) {
        let rig = Rig::new(fleet).await;
        let learner = rig.spawn_learner("learner", None);
        rig.wait_alive().await;
        (rig, learner)
    }

    /// Waits (bounded) for the learner's liveliness token: its subscriber is up then.
    async fn wait_alive(&self) {
        let deadline = Instant::now() + Duration::from_secs(15);
        while !self.learner_visible().await {
            assert!(Instant::now() < deadline, "learner never came up");
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    }

    /// Whether the learner's liveliness token answers (within 300 ms).
    async fn learner_visible(&self) -> bool {
        let replies = self
            .session
            .liveliness()
            .get(self.keys.alive(Role::Learner, "learner").unwrap())
            .timeout(Duration::from_millis(300))
            .await
            .unwrap();
        replies.recv_async().await.is_ok()
    }

    /// A good batch of `n` transitions drawn from the grid.
    fn batch(&self, run_id: u64, seq: u64, n: usize) -> TransitionBatch<'static> {
        let mut env = GridWorld::new(EnvArgs::default().grid_config())
            .unwrap()
            .with_noise_seed(run_id * 1000 + seq);
        let ts: Vec<_> = (0..n)
            .map(|i| env.step((i % 4) as u16).transition)
            .collect();
        BatchStamp {
            fleet: self.fleet.clone(),
            env_hash: self.env_hash,
            source: Source::Sim,
            worker_id: "t0".into(),
            run_id,
        }
        .batch(seq, 0, 0, PackedTransitions::from_transitions(&ts))
        .into_owned()
    }

    /// Sends [`Rig::batch`]`(run_id, seq, n)`.
    fn send_batch(&self, run_id: u64, seq: u64, n: usize) {
        self.send(encode(&self.batch(run_id, seq, n)).unwrap());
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
    let (rig, learner) = Rig::with_learner("bad").await;
    rig.send_batch(1, 0, 100);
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
    rig.send_batch(1, 1, 100);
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
    let l = stop(learner);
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
    let first = rig.spawn_learner("first", Some(&ckpt));
    rig.wait_alive().await;
    for seq in 0..5 {
        rig.send_batch(7, seq, 200);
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
    let s1 = stop(first);
    let v1 = s1["policy_version"].as_u64().unwrap();
    assert!(v1 >= 1);
    assert_eq!(s1["sim_transitions"], 1000);

    let second = rig.spawn_learner("second", Some(&ckpt));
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
    rig.send_batch(7, 2, 200);
    rig.send_batch(7, 5, 200);
    let st = rig
        .wait_stats(|s| s.sim_transitions == 1200 && s.duplicates == 1)
        .await;
    assert!(st.policy_version > v1);
    let s2 = stop(second);
    assert_eq!(s2["sim_count_total"].as_f64().unwrap(), 1200.0);
    assert_eq!(s2["per_worker"]["t0"], 1200);
}

#[tokio::test(flavor = "multi_thread")]
async fn a_checkpoint_of_another_agent_configuration_is_refused_by_name() {
    let rig = Rig::new("agent-config").await;
    let ckpt = rig.dir.join("learner.ckpt");
    let made = rig.spawn_learner("made", Some(&ckpt));
    rig.wait_alive().await;
    let deadline = Instant::now() + Duration::from_secs(10);
    while !ckpt.exists() {
        assert!(Instant::now() < deadline, "no checkpoint written");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    stop(made);
    let mut other = rig.spawn_learner_with("other", Some(&ckpt), &["--agent", "rmax"], &[]);
    let status = other
        .wait_or_kill(Duration::from_secs(15))
        .expect("the learner neither refused nor stopped");
    let log = std::fs::read_to_string(rig.dir.join("other.log")).unwrap();
    assert!(!status.success(), "it resumed: {log}");
    assert!(
        log.contains("another agent configuration")
            && log.contains("agent: checkpoint sc_rmax_auto, this learner rmax"),
        "{log}"
    );
    // The same flags resume it.
    let again = rig.spawn_learner("again", Some(&ckpt));
    rig.wait_alive().await;
    stop(again);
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
    let (rig, learner) = Rig::with_learner("json").await;
    rig.send_batch(3, 0, 500);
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
    stop(learner);
}

#[tokio::test(flavor = "multi_thread")]
async fn a_planner_panic_ends_the_learner_within_a_second_and_its_liveliness_with_it() {
    let rig = Rig::new("panic").await;
    let switch = [("SNAKE_FAULT_SWITCHES", "planner_panic")];
    let mut learner = rig.spawn_learner_with("learner", None, &[], &switch);
    rig.wait_alive().await;
    // The first batch makes the ingest thread ask for a policy within 50 ms; the armed
    // planner panics on that request.
    rig.send_batch(1, 0, 100);
    let sent = Instant::now();
    let status = learner
        .wait_or_kill(Duration::from_secs(10))
        .expect("the learner outlived its planner");
    let exited_after = sent.elapsed();
    assert_eq!(
        status.code(),
        Some(keyexprs::runtime::EXIT_PANIC),
        "{status:?}"
    );
    assert!(
        exited_after < Duration::from_secs(1),
        "exited {exited_after:?} after the batch"
    );
    let log = std::fs::read_to_string(rig.dir.join("learner.log")).unwrap();
    assert!(log.contains("fault switch planner_panic"), "{log}");
    let deadline = Instant::now() + Duration::from_secs(2);
    while rig.learner_visible().await {
        assert!(
            Instant::now() < deadline,
            "the dead learner's token is still visible"
        );
    }
}

#[tokio::test(flavor = "multi_thread")]
async fn the_stats_report_checkpoint_and_planner_health() {
    let rig = Rig::new("health").await;
    let learner = rig.spawn_learner("learner", Some(&rig.dir.join("learner.ckpt")));
    rig.wait_alive().await;
    rig.send_batch(1, 0, 100);
    let st = rig
        .wait_stats(|s| s.policy_version >= 1 && s.checkpoint_age_s.is_some())
        .await;
    assert!(st.planner_alive);
    assert_eq!(st.checkpoint_failures, 0);
    // Checkpointed on the 100 ms ack cadence; stats every 100 ms.
    assert!(st.checkpoint_age_s.unwrap() < 1.0, "{st:?}");
    assert!(st.last_plan_age_s.is_some_and(|a| a < 10.0), "{st:?}");
    assert!(st.last_plan_s.is_some_and(|t| t >= 0.0), "{st:?}");
    stop(learner);

    // A checkpoint that can no longer be written (its directory became a file) is counted,
    // and the age of the last good one grows.
    let dir = rig.dir.join("state");
    std::fs::create_dir(&dir).unwrap();
    let learner = rig.spawn_learner("blocked", Some(&dir.join("learner.ckpt")));
    rig.wait_alive().await;
    std::fs::remove_dir_all(&dir).unwrap();
    std::fs::write(&dir, b"not a directory").unwrap();
    // A batch larger than the state makes the next round a snapshot, which cannot be written.
    rig.send_batch(2, 0, 40_000);
    let st = rig.wait_stats(|s| s.checkpoint_failures >= 5).await;
    // Five failures on the 100 ms cadence: the last good checkpoint is at least 0.4 s old.
    assert!(st.checkpoint_age_s.is_none_or(|a| a >= 0.4), "{st:?}");
    assert!(st.planner_alive);
    drop(learner);
}

/// Waits (bounded) for an ack on `ack/t0` from learner `from`.
async fn ack_from(rig: &Rig, from: &str) -> Ack {
    let sub = rig
        .session
        .declare_subscriber(rig.keys.ack("t0").unwrap())
        .await
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(15);
    while Instant::now() < deadline {
        if let Ok(Ok(s)) = tokio::time::timeout(Duration::from_millis(500), sub.recv_async()).await
        {
            let ack: Ack = decode(&s.payload().to_bytes()).unwrap();
            if ack.learner_id == from {
                return ack;
            }
        }
    }
    panic!("no ack from {from}");
}

#[tokio::test(flavor = "multi_thread")]
async fn a_learner_is_durable_by_default_locks_its_state_and_acks_say_so() {
    let rig = Rig::new("durable").await;
    let learner = rig.spawn_learner("learner", None);
    rig.wait_alive().await;
    rig.send_batch(1, 0, 100);
    let ack = ack_from(&rig, "learner").await;
    assert!(ack.durable, "{ack:?}");
    let ckpt = rig
        .dir
        .join("xdg-state/snake-rl/durable/learner")
        .join(learner::CHECKPOINT_FILE);
    assert!(
        ckpt.exists(),
        "no checkpoint at the default {}",
        ckpt.display()
    );

    // A second learner on the same state is refused while the first runs, naming the lock.
    let mut second = rig.spawn_learner("second", None);
    let deadline = Instant::now() + Duration::from_secs(15);
    let status = loop {
        if let Some(s) = second.exited() {
            break s;
        }
        assert!(Instant::now() < deadline, "the second learner did not stop");
        tokio::time::sleep(Duration::from_millis(50)).await;
    };
    assert!(!status.success());
    let log = std::fs::read_to_string(rig.dir.join("second.log")).unwrap();
    assert!(log.contains("is held by another learner"), "{log}");

    // Restarted, it resumes: the same epoch, the counts kept.
    stop(learner);
    let learner = rig.spawn_learner("learner", None);
    rig.wait_alive().await;
    rig.send_batch(1, 1, 50);
    let again = ack_from(&rig, "learner").await;
    assert_eq!((again.epoch, again.durable), (ack.epoch, true));
    let st = rig.wait_stats(|s| s.sim_transitions >= 150).await;
    assert_eq!(st.sim_transitions, 150);
    stop(learner);

    // An ephemeral learner writes nothing, and says so in its acks.
    let eph = rig.spawn_learner_with("eph", None, &["--id", "eph", "--ephemeral"], &[]);
    let mut ack = None;
    for _ in 0..15 {
        rig.send_batch(2, 0, 10);
        if let Ok(a) = tokio::time::timeout(Duration::from_secs(1), ack_from(&rig, "eph")).await {
            ack = Some(a);
            break;
        }
    }
    let ack = ack.expect("no ack from the ephemeral learner within 15 s");
    assert!(!ack.durable);
    assert!(!rig.dir.join("xdg-state/snake-rl/durable/eph").exists());
    stop(eph);
}

#[tokio::test(flavor = "multi_thread")]
async fn a_killed_learner_resumes_everything_it_acknowledged_from_its_ingest_log() {
    let rig = Rig::new("killed").await;
    let mut learner = rig.spawn_learner("learner", None);
    rig.wait_alive().await;
    for seq in 0..3 {
        rig.send_batch(1, seq, 40);
    }
    let deadline = Instant::now() + Duration::from_secs(15);
    loop {
        let ack = ack_from(&rig, "learner").await;
        if ack.runs.iter().any(|r| r.highest_contiguous_seq == 2) {
            break;
        }
        assert!(Instant::now() < deadline, "never acknowledged all three");
    }
    // SIGKILL: no shutdown snapshot; what was acknowledged is in the ingest log.
    learner.kill();
    let state = rig.dir.join("xdg-state/snake-rl/killed/learner");
    let logged: u64 = std::fs::read_dir(&state)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().contains(".log-"))
        .map(|e| e.metadata().unwrap().len())
        .sum();
    assert!(logged > 0, "nothing in the ingest log");
    let learner = rig.spawn_learner("learner-2", None);
    rig.wait_alive().await;
    let st = rig.wait_stats(|s| s.sim_transitions >= 120).await;
    assert_eq!(st.sim_transitions, 120);
    // The batches come again (the sender missed the acks): duplicates, not counted twice.
    rig.send_batch(1, 1, 40);
    let st = rig.wait_stats(|s| s.duplicates >= 1).await;
    assert_eq!(st.sim_transitions, 120);
    stop(learner);
}
