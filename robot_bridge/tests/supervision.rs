//! No thread dies alone behind a live process: when the journal returns ENOSPC, or the
//! control or the courier thread panics, while the valves are driven, the robot vents and
//! [`Bridge::run`] ends with an error that names the cause (the process exits non-zero, and
//! systemd restarts it), long before its duration; the hardware dead-man's heartbeat stops.

mod common;

use common::{config, policy};
use keyexprs::runtime::{free_port, ZenohArgs};
use robot_bridge::Bridge;
use std::time::{Duration, Instant};

const FLEET: &str = "supervision";

/// Starts a bridge, drives its valves, arms `switch` and runs the bridge for a minute: it
/// must end within `limit`, vented, with an error holding `expected`.
async fn dies_vented(switch: &str, expected: &str, limit: Duration) {
    let zenoh = ZenohArgs {
        fleet: FLEET.into(),
        listen: vec![format!("tcp/127.0.0.1:{}", free_port().unwrap())],
        ..ZenohArgs::default()
    };
    let bridge = Bridge::start(
        config(&format!("supervision-{switch}")),
        &zenoh,
        Duration::ZERO,
    )
    .await
    .unwrap();
    let probe = bridge.probe().unwrap().clone();
    bridge.inputs().offer_policy(policy(FLEET, 1));
    let deadline = Instant::now() + Duration::from_secs(10);
    while probe.max_duty() == 0.0 || probe.vented_since().is_some() {
        assert!(
            Instant::now() < deadline,
            "{switch}: the valves never moved"
        );
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    std::env::set_var("SNAKE_FAULT_SWITCHES", switch);
    let started = Instant::now();
    let ended = tokio::time::timeout(limit, bridge.run(Some(60.0))).await;
    std::env::remove_var("SNAKE_FAULT_SWITCHES");
    let err = match ended {
        Err(_) => panic!("{switch}: the bridge outlived its failed thread for {limit:?}"),
        Ok(Ok(_)) => panic!("{switch}: the bridge ended without an error"),
        Ok(Err(e)) => format!("{e:#}"),
    };
    assert!(err.contains(expected), "{switch}: {err}");
    assert!(
        err.contains("thread ended before a stop"),
        "{switch}: {err}"
    );
    let vented = probe
        .vented_since()
        .unwrap_or_else(|| panic!("{switch}: the valves were left driven"));
    assert!(vented >= started, "{switch}: vented before the fault");
    // The hardware dead-man's heartbeat beat while the loop ran, and has stopped.
    let beats = probe.heartbeats();
    assert!(beats > 0, "{switch}: no heartbeat while the loop ran");
    tokio::time::sleep(Duration::from_millis(200)).await;
    assert_eq!(probe.heartbeats(), beats, "{switch}: the heartbeat goes on");
}

#[tokio::test(flavor = "multi_thread")]
async fn a_thread_that_dies_vents_the_robot_and_ends_the_bridge() {
    // This binary's only test: nothing else reads the environment meanwhile. A primitive
    // lasts about 2 s, so a transition (the journal's next append) comes within 4 s.
    dies_vented(
        "journal_enospc",
        "No space left on device",
        Duration::from_secs(10),
    )
    .await;
    dies_vented(
        "control_panic",
        "control thread panicked",
        Duration::from_secs(5),
    )
    .await;
    dies_vented(
        "courier_panic",
        "courier thread panicked",
        Duration::from_secs(10),
    )
    .await;
}
