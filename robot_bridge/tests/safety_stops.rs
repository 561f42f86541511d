//! Safety on a real in-process bridge (virtual robot, real 60 Hz loop): e-stop latency from
//! the `cmd/estop` key and from the e-stop file (each latched until released on the key),
//! and safe stops on a stale policy and on a lost pose. Latency is measured from just before
//! the command is sent to the instant the virtual valves were vented (the robot's valve
//! probe). The e-stop's target, one control period, is a figure of `bench-bridge`
//! (`estops_within_one_period`), not of this test: a shared, noisy machine may delay one
//! tick. The bound here, six periods, still fails a bridge that reads the e-stop only
//! between primitives (2 s) or with its policy.

mod common;

use agents::envs::snake::Pose2;
use common::{bridge_and_peer, config, dir, policy};
use keyexprs::runtime::ZenohArgs;
use keyexprs::FleetKeys;
use keyexprs::{EStop, SafetyState};
use robot_bridge::config::PoseSourceKind;
use robot_bridge::Bridge;
use std::time::{Duration, Instant};

const PERIOD: Duration = Duration::from_micros(16_667);

/// The JSON message on `cmd/estop/test` that engages or releases the e-stop.
fn estop(engage: bool) -> Vec<u8> {
    serde_json::to_vec(&EStop::command(engage, "test", "test")).unwrap()
}

async fn wait_for(what: &str, within: Duration, mut f: impl FnMut() -> bool) {
    let deadline = Instant::now() + within;
    while !f() {
        assert!(Instant::now() < deadline, "timed out waiting for {what}");
        tokio::time::sleep(Duration::from_millis(2)).await;
    }
}

/// A session with no endpoints at all (the stale and lost-pose tests need no network).
fn local() -> ZenohArgs {
    ZenohArgs {
        fleet: "default".into(),
        ..ZenohArgs::default()
    }
}

#[tokio::test(flavor = "multi_thread")]
async fn estop_vents_within_a_few_periods() {
    let fleet = "estop";
    let mut cfg = config("estop");
    let estop_file = dir("estop").join("ESTOP");
    cfg.estop_file = Some(estop_file.clone());
    let (bridge, operator) = bridge_and_peer(fleet, cfg).await;
    let keys = FleetKeys::new(fleet).unwrap();
    let publisher = operator
        .declare_publisher(keys.estop("test").unwrap())
        .await
        .unwrap();
    let probe = bridge.probe().unwrap().clone();
    bridge.inputs().offer_policy(policy(fleet, 1));
    tokio::time::sleep(Duration::from_millis(500)).await;
    let mut latencies = Vec::new();
    for round in 0..6 {
        wait_for("acting with open valves", Duration::from_secs(5), || {
            bridge.status().safety.state == SafetyState::Acting && probe.vented_since().is_none()
        })
        .await;
        // Land the command at a random point of the control period.
        tokio::time::sleep(Duration::from_micros(2_777 * round)).await;
        let sent = Instant::now();
        if round % 2 == 0 {
            publisher.put(estop(true)).await.unwrap();
        } else {
            std::fs::write(&estop_file, b"").unwrap();
        }
        let want = if round % 2 == 0 {
            SafetyState::EstopRemote
        } else {
            SafetyState::EstopLocal
        };
        // The loop vents first and publishes its state right after: wait for both, then
        // take the latency from the pin record.
        wait_for(
            "the valves to vent in the e-stop state",
            Duration::from_secs(1),
            || probe.vented_since().is_some() && bridge.status().safety.state == want,
        )
        .await;
        let latency = probe
            .vented_since()
            .unwrap()
            .saturating_duration_since(sent);
        latencies.push(latency);
        println!(
            "e-stop via {}: vented after {latency:?}",
            if round % 2 == 0 { "cmd/estop" } else { "file" }
        );
        // Stays vented while engaged, and the hardware dead-man's heartbeat is silent (one
        // beat may have gone out in the tick that saw the command).
        let beats = probe.heartbeats();
        tokio::time::sleep(Duration::from_millis(100)).await;
        assert!(probe.vented_since().is_some());
        assert!(
            probe.heartbeats() <= beats + 1,
            "the heartbeat went on during the e-stop"
        );
        if round % 2 == 1 {
            // Taking the file away ends the file's e-stop, not the latch.
            std::fs::remove_file(&estop_file).unwrap();
            wait_for("the latched state", Duration::from_secs(1), || {
                bridge.status().safety.state == SafetyState::EstopLatched
            })
            .await;
            tokio::time::sleep(Duration::from_millis(100)).await;
            assert!(
                probe.vented_since().is_some(),
                "the latch let the valves open"
            );
        }
        // Only an explicit release moves the robot again.
        publisher.put(estop(false)).await.unwrap();
        let beats = probe.heartbeats();
        wait_for("the heartbeat to resume", Duration::from_secs(1), || {
            probe.heartbeats() > beats + 1
        })
        .await;
    }
    let worst = latencies.iter().max().unwrap();
    assert!(
        *worst < 6 * PERIOD,
        "worst e-stop latency {worst:?} >= six periods"
    );
    let s = bridge.shutdown().await.unwrap();
    assert_eq!(s.stats.estops, 6);
    assert!(s.stats.max_duty_commanded <= 0.9 + 1e-12);
    operator.close().await.unwrap();
}

#[tokio::test(flavor = "multi_thread")]
async fn a_stale_policy_brings_a_safe_stop() {
    let mut cfg = config("stale");
    cfg.policy_max_age_s = 0.5;
    let bridge = Bridge::start(cfg, &local(), Duration::ZERO).await.unwrap();
    let probe = bridge.probe().unwrap().clone();
    assert_eq!(bridge.status().safety.state, SafetyState::NoPolicy);
    bridge.inputs().offer_policy(policy("default", 1));
    let got = Instant::now();
    wait_for("acting", Duration::from_secs(2), || {
        bridge.status().safety.state == SafetyState::Acting && probe.vented_since().is_none()
    })
    .await;
    wait_for("a stale-policy stop", Duration::from_secs(2), || {
        bridge.status().safety.state == SafetyState::StalePolicy
    })
    .await;
    let stopped = probe.vented_since().expect("vented");
    let after = stopped.saturating_duration_since(got);
    println!("stale policy: vented {after:?} after the policy arrived (max age 0.5 s)");
    assert!(after >= Duration::from_millis(500), "{after:?}");
    assert!(after < Duration::from_millis(500) + 2 * PERIOD, "{after:?}");
    let s = bridge.shutdown().await.unwrap();
    assert!(s.stats.aborted_primitives >= 1);
}

#[tokio::test(flavor = "multi_thread")]
async fn a_lost_pose_brings_a_safe_stop() {
    let mut cfg = config("pose");
    cfg.pose = PoseSourceKind::Zenoh;
    cfg.pose_timeout_s = 0.1;
    let bridge = Bridge::start(cfg, &local(), Duration::ZERO).await.unwrap();
    let probe = bridge.probe().unwrap().clone();
    bridge.inputs().offer_policy(policy("default", 1));
    let pose = Pose2 {
        x: 0.75,
        y: 0.75,
        theta: 0.0,
    };
    let start = Instant::now();
    let mut last_pose = start;
    while start.elapsed() < Duration::from_millis(600) {
        bridge.inputs().set_pose(pose);
        last_pose = Instant::now();
        tokio::time::sleep(Duration::from_millis(10)).await;
        if start.elapsed() > Duration::from_millis(300) {
            assert_eq!(bridge.status().safety.state, SafetyState::Acting);
            assert!(probe.vented_since().is_none());
        }
    }
    wait_for("a lost-pose stop", Duration::from_secs(2), || {
        bridge.status().safety.state == SafetyState::LostPose
    })
    .await;
    let after = probe
        .vented_since()
        .expect("vented")
        .saturating_duration_since(last_pose);
    println!("lost pose: vented {after:?} after the last pose (timeout 0.1 s)");
    assert!(after >= Duration::from_millis(100), "{after:?}");
    assert!(after < Duration::from_millis(100) + 2 * PERIOD, "{after:?}");
    bridge.shutdown().await.unwrap();
}

/// The e-stop key fails safe: an engage of another schema engages, a release of another
/// schema does not release, and an unreadable message engages.
#[tokio::test(flavor = "multi_thread")]
async fn an_estop_of_another_schema_or_unreadable_engages_and_never_releases() {
    let fleet = "estop-schema";
    let (bridge, operator) = bridge_and_peer(fleet, config("estop-schema")).await;
    let keys = FleetKeys::new(fleet).unwrap();
    let publisher = operator
        .declare_publisher(keys.estop("test").unwrap())
        .await
        .unwrap();
    bridge.inputs().offer_policy(policy(fleet, 1));
    let acting = || bridge.status().safety.state == SafetyState::Acting;
    let stopped = || bridge.status().safety.state == SafetyState::EstopRemote;
    let old = |engage: bool| format!(r#"{{"schema_version":1,"engage":{engage},"reason":"old"}}"#);
    wait_for("acting", Duration::from_secs(5), acting).await;
    publisher.put(old(true)).await.unwrap();
    wait_for(
        "an old-schema engage to stop",
        Duration::from_secs(2),
        stopped,
    )
    .await;
    publisher.put(old(false)).await.unwrap();
    tokio::time::sleep(Duration::from_millis(300)).await;
    assert!(stopped(), "an old-schema release released the robot");
    // The key names who releases: a release on test's key that claims another does not.
    let mut forged: EStop = serde_json::from_slice(&estop(false)).unwrap();
    forged.by = "mallory".into();
    publisher
        .put(serde_json::to_vec(&forged).unwrap())
        .await
        .unwrap();
    tokio::time::sleep(Duration::from_millis(300)).await;
    assert!(
        stopped(),
        "a release claiming another operator released the robot"
    );
    publisher.put(estop(false)).await.unwrap();
    wait_for("the current release", Duration::from_secs(2), acting).await;
    publisher.put(b"\x00garbage".to_vec()).await.unwrap();
    wait_for(
        "an unreadable e-stop to stop",
        Duration::from_secs(2),
        stopped,
    )
    .await;
    let s = bridge.shutdown().await.unwrap();
    assert!(s.stats.bad_inputs >= 4, "{}", s.stats.bad_inputs);
    operator.close().await.unwrap();
}
