//! `snakectl top --once` and `learner --curve` against a real cluster: every node's row with
//! its numbers, the learner's rejects equal to the malformed payloads sent, and a learning
//! curve with rows and a plot.

use crate::common;

use common::Cluster;
use keyexprs::{BridgeStats, JitterStats, JournalStats, SafetyState};
use keyexprs::{Role, Source, WorkerStats};
use std::time::Duration;

#[tokio::test(flavor = "multi_thread")]
async fn top_shows_every_node_and_the_learner_writes_its_curve() {
    let c = Cluster::new("top").await;
    let curve = c.dir.join("curve");
    let (mut learner, mut w0, mut w1) = c
        .learning(&["--curve", &curve.display().to_string()], "2000", 20_000)
        .await;
    let key = c.keys.transitions(Source::Sim, "garbage").unwrap();
    for bad in [&b"\x01\x02"[..], b"", b"\x01not a batch"] {
        c.session.put(&key, bad).await.unwrap();
    }
    // A robot bridge's stats, as the bridge publishes them (no robot in this test), every
    // 250 ms, 30 transitions apart (120/s), until top has exited.
    let robot_key = c.keys.stats(Role::Robot, "pi").unwrap();
    let robot = |transitions: u64| BridgeStats {
        worker: WorkerStats {
            id: "pi".into(),
            env: "snake".into(),
            n_envs: 1,
            policy_version: 1,
            transitions,
            batches_sent: 1,
            batches_resent: 0,
            acked_transitions: 0,
            buffered_batches: 0,
            dropped_batches: 0,
            dropped_transitions: 0,
            episodes: 0,
            mean_return: 0.0,
            learner_alive: true,
        },
        hardware: "virtual".into(),
        safety: SafetyState::EstopRemote,
        safe_stops: 1,
        estops: 1,
        aborted_primitives: 0,
        policy_age_s: 0.1,
        pose_age_s: 0.01,
        max_duty_commanded: 0.5,
        jitter: JitterStats {
            overruns: 4,
            ..JitterStats::default()
        },
        journal: JournalStats::default(),
        bad_inputs: 7,
        pose: None,
    };
    let publishing = {
        let session = c.session.clone();
        tokio::spawn(async move {
            for i in 0u64.. {
                let json = keyexprs::to_json(&robot(100 + 30 * i)).unwrap();
                session.put(&robot_key, json).await.unwrap();
                tokio::time::sleep(Duration::from_millis(250)).await;
            }
        })
    };
    let mut top = c.spawn(
        "top",
        &["top", "--once", "--json"],
        &["--collect-ms", "1500"],
    );
    c.finished_plain(&mut top, Duration::from_secs(20));
    publishing.abort();
    let rows: Vec<serde_json::Value> = serde_json::from_str(
        std::fs::read_to_string(c.dir.join("top.out"))
            .unwrap()
            .trim(),
    )
    .unwrap();
    let row = |role: &str, id: &str| {
        rows.iter()
            .find(|r| r["role"] == role && r["id"] == id)
            .unwrap_or_else(|| panic!("no row for {role} {id}: {rows:?}"))
            .clone()
    };
    let l = row("learner", "learner");
    assert_eq!(l["alive"], true);
    assert_eq!(l["rejects"], 3, "{l}");
    assert!(l["rate"].as_f64().unwrap() > 0.0 && l["policy_version"].as_u64().unwrap() > 0);
    for w in ["w0", "w1"] {
        let r = row("sim", w);
        assert_eq!(r["alive"], true);
        assert!(r["rate"].as_f64().unwrap() > 1000.0, "{r}");
        assert!(r["policy_version"].as_u64().unwrap() > 0, "{r}");
        assert!(r["policy_lag"].as_f64().is_some(), "{r}");
        assert_eq!(r["drops"], 0);
    }
    let r = row("robot", "pi");
    assert_eq!(r["alive"], false, "stats without a liveliness token");
    assert_eq!(r["safety"], "estop_remote");
    assert_eq!(
        (r["rejects"].as_u64(), r["errors"].as_u64()),
        (Some(7), Some(4))
    );
    let rate = r["rate"].as_f64().unwrap();
    assert!(
        (80.0..160.0).contains(&rate),
        "30 transitions per 250 ms: {rate}"
    );
    let _ = c.summary(&mut w0);
    let _ = c.summary(&mut w1);
    let _ = c.summary(&mut learner);
    let csv = std::fs::read_to_string(curve.join("curve.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(lines.next(), Some(learner::curve::CSV_HEADER));
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert!(rows.len() >= 3, "{csv}");
    let samples: Vec<u64> = rows.iter().map(|r| r[2].parse().unwrap()).collect();
    assert!(samples.windows(2).all(|w| w[0] <= w[1]) && samples[samples.len() - 1] > 20_000);
    let last = &rows[rows.len() - 1];
    assert!(
        last[8].parse::<u64>().unwrap() > 0,
        "no sim episode in the curve: {csv}"
    );
    assert!(last[6].parse::<f64>().is_ok(), "no sim return: {csv}");
    let svg = std::fs::read_to_string(curve.join("curve.svg")).unwrap();
    assert!(svg.contains("known fraction") && svg.contains("<polyline"));
}
