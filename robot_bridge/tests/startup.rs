//! Vent first: the bridge claims the valves and vents them before it reads its MDP, opens
//! the journal or touches the network, and a start-up that fails at any later step leaves
//! them vented with nothing left running. The virtual robot's valve probe is the pin record:
//! for each step of `STARTUP_STEPS` the fault switch makes it fail, and so do two real
//! faults (a journal directory that is a file, a Zenoh config that does not exist).

mod common;

use common::{config, policy};
use keyexprs::runtime::{free_port, ZenohArgs};
use robot_bridge::hardware::Backend;
use robot_bridge::{Bridge, BridgeConfig, STARTUP_STEPS};
use std::sync::Arc;
use std::time::{Duration, Instant};

const FLEET: &str = "startup";

fn zenoh() -> ZenohArgs {
    ZenohArgs {
        fleet: FLEET.into(),
        listen: vec![format!("tcp/127.0.0.1:{}", free_port().unwrap())],
        ..ZenohArgs::default()
    }
}

/// Starts a bridge on `cfg` and `zenoh`, which must fail with `expected` in its message;
/// then the valves are vented since the claim, were never driven, and no thread holds the
/// hardware any more.
async fn fails_vented(what: &str, cfg: BridgeConfig, zenoh: ZenohArgs, expected: &str) {
    let backend = Backend::claim(&cfg).unwrap();
    let probe = backend.probe().unwrap().clone();
    let vented = probe
        .vented_since()
        .unwrap_or_else(|| panic!("{what}: claimed without venting"));
    let err = match Bridge::start_on(backend, cfg, &zenoh, Duration::ZERO).await {
        Ok(_) => panic!("{what}: the start-up did not fail"),
        Err(e) => format!("{e:#}"),
    };
    assert!(err.contains(expected), "{what}: {err}");
    // Time enough for a control thread left behind to drive the valves.
    tokio::time::sleep(Duration::from_millis(200)).await;
    assert_eq!(
        probe.vented_since(),
        Some(vented),
        "{what}: the valves moved"
    );
    assert_eq!(probe.max_duty(), 0.0, "{what}: a valve was driven");
    assert_eq!(
        Arc::strong_count(&probe),
        1,
        "{what}: something still holds the hardware"
    );
}

#[tokio::test(flavor = "multi_thread")]
async fn a_start_up_that_fails_at_any_step_leaves_the_valves_vented() {
    // This binary's only test: nothing else reads the environment meanwhile.
    for step in STARTUP_STEPS {
        std::env::set_var("SNAKE_FAULT_SWITCHES", format!("startup_fails_at_{step}"));
        let cfg = config(&format!("startup-{step}"));
        fails_vented(step, cfg, zenoh(), &format!("{step:?} failed")).await;
    }
    std::env::remove_var("SNAKE_FAULT_SWITCHES");

    let mut cfg = config("startup-journal-file");
    std::fs::create_dir_all(cfg.journal.dir.parent().unwrap()).unwrap();
    std::fs::write(&cfg.journal.dir, b"not a directory").unwrap();
    cfg.journal.dir = cfg.journal.dir.join("journal");
    fails_vented("a journal under a file", cfg, zenoh(), "journal").await;
    let missing = ZenohArgs {
        zenoh_config: Some("/nonexistent/zenoh.json5".into()),
        ..zenoh()
    };
    let cfg = config("startup-zenoh-config");
    fails_vented("a missing zenoh config", cfg, missing, "zenoh.json5").await;

    // The same start-up without a fault runs, and the probe sees the valves driven.
    let backend = Backend::claim(&config("startup-ok")).unwrap();
    let probe = backend.probe().unwrap().clone();
    let bridge = Bridge::start_on(backend, config("startup-ok"), &zenoh(), Duration::ZERO)
        .await
        .unwrap();
    bridge.inputs().offer_policy(policy(FLEET, 1));
    let deadline = Instant::now() + Duration::from_secs(10);
    while probe.max_duty() == 0.0 {
        assert!(Instant::now() < deadline, "the valves never moved");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    bridge.shutdown().await.unwrap();
}
