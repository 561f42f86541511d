//! The distributed loop end to end: real `snakectl learner` / `snakectl sim-worker`
//! processes on 127.0.0.1, a router session in the test, bounded waits, children killed on
//! drop (also when an assertion fails).

use crate::common;
use agents::envs::Environment;
use agents::envs::{GridConfig, GridWorld};
use agents::planning::{Backup, Optimism, ValueIteration};

use common::Cluster;
use keyexprs::runtime::{free_port, ChildProc, ZenohArgs};
use keyexprs::{decode, Ack, LearnerStats, Policy, Role};
use std::path::Path;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// A learner with publish cadence `publish_interval_ms` (the harness's learner publishes every
/// 100 ms).
fn learner(c: &Cluster, publish_interval_ms: &str) -> ChildProc {
    c.spawn(
        "learner",
        &["learner"],
        &[
            "--publish-interval-ms",
            publish_interval_ms,
            "--ack-interval-ms",
            "200",
        ],
    )
}

/// `V*(start) - V^pi(start)` of `policy` on the grid, relative to `V*(start)`.
fn relative_policy_gap(policy: &Policy) -> f64 {
    let grid = GridWorld::new(GridConfig::default()).unwrap();
    let spec = grid.spec();
    let backup = Backup::new(&spec.ram, &spec.task);
    let vi = ValueIteration::default();
    let n = spec.ram.spec().n_states;
    let (mut v_star, mut pi_star) = (vec![0.0; n], vec![0; n]);
    backup.solve(
        &vi,
        grid.true_probs(),
        Optimism::NONE,
        &mut v_star,
        &mut pi_star,
    );
    let v_pi = backup.evaluate(&vi, grid.true_probs(), &policy.actions);
    let start = spec.task.start as usize;
    (v_star[start] - v_pi[start]) / v_star[start]
}

#[tokio::test(flavor = "multi_thread")]
async fn three_workers_and_a_learner_converge_on_the_grid() {
    let c = Cluster::new("converge").await;
    let _learner = learner(&c, "100");
    let _workers: Vec<ChildProc> = (0..3)
        .map(|i| c.worker(&format!("w{i}"), i, "2000", &[]))
        .collect();
    let first = c.wait_policy(Duration::from_secs(20), |_| true).await;
    assert!(
        relative_policy_gap(&first) > 0.05,
        "the first policy is already optimal: no test"
    );
    let p = c
        .wait_policy(Duration::from_secs(90), |p| relative_policy_gap(p) <= 0.05)
        .await;
    assert_eq!(p.agent, "sc_rmax_auto", "the default learns K");
    assert!(p.sim_transitions > 0 && p.version > first.version);
    let stats: LearnerStats = {
        let sub = c
            .session
            .declare_subscriber(c.keys.stats(Role::Learner, "learner").unwrap())
            .await
            .unwrap();
        let s = tokio::time::timeout(Duration::from_secs(5), sub.recv_async())
            .await
            .unwrap()
            .unwrap();
        keyexprs::from_json(&s.payload().to_bytes()).unwrap()
    };
    let ids: Vec<&str> = stats.lag.iter().map(|l| l.worker_id.as_str()).collect();
    assert_eq!(ids, ["w0", "w1", "w2"], "every worker contributed");
    println!(
        "converged at policy v{} after {} transitions",
        p.version, p.sim_transitions
    );
}

#[tokio::test(flavor = "multi_thread")]
async fn a_killed_worker_does_not_stop_learning_and_counts_equal_the_acks() {
    let c = Cluster::new("sigkill").await;
    let last_ack: Arc<Mutex<Option<Ack>>> = Arc::default();
    let _acks = {
        let last_ack = last_ack.clone();
        c.session
            .declare_subscriber(c.keys.ack("w1").unwrap())
            .callback(move |s| {
                if let Ok(a) = decode::<Ack>(&s.payload().to_bytes()) {
                    *last_ack.lock().unwrap() = Some(a);
                }
            })
            .await
            .unwrap()
    };
    let mut learner = learner(&c, "100");
    let mut w0 = c.worker("w0", 0, "1000", &[]);
    let mut w1 = c.worker("w1", 1, "1000", &[]);
    let mut w2 = c.worker("w2", 2, "1000", &[]);
    c.wait_policy(Duration::from_secs(20), |p| p.sim_transitions > 10_000)
        .await;
    w1.kill();
    let at_kill = c.latest_policy().await.unwrap();
    c.wait_policy(Duration::from_secs(20), |p| {
        p.version >= at_kill.version + 5 && p.sim_transitions >= at_kill.sim_transitions + 10_000
    })
    .await;
    let s0 = c.summary(&mut w0);
    let s2 = c.summary(&mut w2);
    let l = c.summary(&mut learner);
    let w1_acked: u64 = {
        let ack = last_ack
            .lock()
            .unwrap()
            .clone()
            .expect("w1 was acknowledged");
        ack.runs.iter().map(|r| r.transitions).sum()
    };
    let per = &l["per_worker"];
    assert_eq!(per["w0"], s0["acked_transitions"]);
    assert_eq!(per["w2"], s2["acked_transitions"]);
    assert_eq!(per["w1"].as_u64().unwrap(), w1_acked);
    assert_eq!(s0["buffered_batches"], 0);
    assert_eq!(s2["buffered_batches"], 0);
    let total = s0["acked_transitions"].as_u64().unwrap()
        + s2["acked_transitions"].as_u64().unwrap()
        + w1_acked;
    assert_eq!(l["sim_transitions"].as_u64().unwrap(), total);
    assert_eq!(l["sim_count_total"].as_f64().unwrap(), total as f64);
    assert_eq!(l["duplicates"], 0);
}

#[tokio::test(flavor = "multi_thread")]
async fn a_late_joining_worker_holds_the_latest_policy_within_a_second() {
    let c = Cluster::new("latejoin").await;
    let _learner = learner(&c, "3000");
    let _w0 = c.worker("w0", 0, "100", &[]);
    // Slow cadence: the version stays put while the late joiner starts.
    let before = c.wait_policy(Duration::from_secs(20), |_| true).await;
    let late = c.worker("late", 9, "500", &[]);
    let out = c.dir.join("late.out");
    let deadline = Instant::now() + Duration::from_secs(10);
    let event = loop {
        let text = std::fs::read_to_string(&out).unwrap_or_default();
        if let Some(e) = text
            .lines()
            .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
            .find(|v| v["event"] == "policy")
        {
            break e;
        }
        assert!(
            Instant::now() < deadline,
            "the late worker never got a policy"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    drop(late);
    assert!(event["version"].as_u64().unwrap() >= before.version);
    let ms = event["ms_since_start"].as_u64().unwrap();
    assert!(ms <= 1000, "took {ms} ms");
}

#[tokio::test(flavor = "multi_thread")]
async fn snakectl_up_runs_watches_and_lists_a_cluster() {
    let dir = std::env::temp_dir().join(format!("snakectl-up-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let endpoint = format!("tcp/127.0.0.1:{}", free_port().unwrap());
    let exe = Path::new(env!("CARGO_BIN_EXE_snakectl"));
    let args: Vec<String> = [
        "up",
        "--workers",
        "2",
        "--duration",
        "8",
        "--fleet",
        "up",
        "--listen",
        &endpoint,
        "--log-dir",
    ]
    .iter()
    .map(|s| s.to_string())
    .chain([
        dir.join("logs").display().to_string(),
        "--state-dir".into(),
        dir.join("state").display().to_string(),
        "--json".into(),
        dir.join("up.json").display().to_string(),
    ])
    .collect();
    let mut up = ChildProc::spawn("up", exe, &args, &dir).unwrap();
    let client = |cmd: &[&str]| -> Vec<String> {
        let mut a: Vec<String> = cmd.iter().map(|s| s.to_string()).collect();
        a.extend(ZenohArgs::client_of("up", &endpoint).to_cli());
        a
    };
    std::thread::sleep(Duration::from_secs(3));
    let mut watch = ChildProc::spawn(
        "watch",
        exe,
        &client(&["watch", "policy", "--count", "3", "--json"]),
        &dir,
    )
    .unwrap();
    let status = std::process::Command::new(exe)
        .args(client(&["status"]))
        .output()
        .unwrap();
    let listed = String::from_utf8_lossy(&status.stdout).to_string();
    for node in ["learner  learner", "sim      w0", "sim      w1"] {
        assert!(listed.contains(node), "status lacks {node:?}: {listed}");
    }
    assert!(watch
        .wait_or_kill(Duration::from_secs(10))
        .is_some_and(|s| s.success()));
    let versions: Vec<u64> = std::fs::read_to_string(dir.join("watch.out"))
        .unwrap()
        .lines()
        .map(|l| {
            serde_json::from_str::<serde_json::Value>(l).unwrap()["version"]
                .as_u64()
                .unwrap()
        })
        .collect();
    assert_eq!(versions.len(), 3);
    assert!(versions.windows(2).all(|w| w[0] < w[1]), "{versions:?}");
    assert!(up
        .wait_or_kill(Duration::from_secs(40))
        .is_some_and(|s| s.success()));
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("up.json")).unwrap()).unwrap();
    let l = &summary["learner"];
    assert!(l["policy_version"].as_u64().unwrap() >= 3);
    for w in ["w0", "w1"] {
        assert_eq!(
            l["per_worker"][w],
            summary["workers"][w]["acked_transitions"]
        );
        assert!(summary["workers"][w]["transitions"].as_u64().unwrap() > 0);
    }
}

#[tokio::test(flavor = "multi_thread")]
async fn snake_workers_slower_than_their_rate_still_stop_promptly() {
    // Two workers share these two cores with the learner and step the physics snake at a
    // few hundred primitives a second each, well under `snakectl up`'s default 500 a second
    // for each of their 4 envs. A worker that owed the missed steps built an ever larger
    // backlog and looked at its stop flag ever less often: `snakectl up --env snake` had to
    // kill its workers, and their summaries were lost.
    let c = Cluster::new("slow-worker").await;
    let _learner = c.learner("learner", &["--env", "snake"]);
    let mut workers: Vec<ChildProc> = (0..2)
        .map(|i| {
            let id = format!("w{i}");
            c.worker(&id, i, "500", &["--env", "snake", "--drain-ms", "500"])
        })
        .collect();
    tokio::time::sleep(Duration::from_secs(15)).await;
    for w in &workers {
        w.terminate();
    }
    let asked = Instant::now();
    for w in &mut workers {
        let summary = c.finished(w, Duration::from_secs(30));
        assert!(summary["transitions"].as_u64().unwrap() > 0, "{summary}");
    }
    let took = asked.elapsed();
    assert!(
        took < Duration::from_secs(3),
        "the workers took {took:?} to stop (drain 0.5 s)"
    );
}
