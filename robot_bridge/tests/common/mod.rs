//! Shared by the in-process bridge tests: scratch directories, a bridge config, a policy, and
//! a bridge with a peer session connected to it.

#![allow(dead_code)] // each test binary uses part of the harness

use keyexprs::runtime::{free_port, Mode, ZenohArgs};
use keyexprs::Policy;
use robot_bridge::{Bridge, BridgeConfig};
use sim::config::SimConfig;
use std::path::PathBuf;
use std::time::Duration;

/// A fresh scratch directory for test `name`, under Cargo's scratch folder for integration
/// tests (`target/tmp`): emptied here, so a rerun replaces it instead of adding one more.
pub fn dir(name: &str) -> PathBuf {
    let d = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("bridge-test-{name}"));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// The default bridge config (virtual robot) journaling under [`dir`], with a permit of
/// ten minutes: these tests offer their policy once, where a learner re-issues it each
/// second (`safety_stops` shortens it to test the stale-policy stop).
pub fn config(name: &str) -> BridgeConfig {
    let mut c = BridgeConfig::default();
    c.journal.dir = dir(name).join("journal");
    c.policy_max_age_s = 600.0;
    c
}

/// A policy for the default snake MDP that always takes the fastest primitive.
pub fn policy(fleet: &str, version: u64) -> Policy {
    let spec = SimConfig::default().task().spec();
    Policy::constant(
        fleet,
        spec.fingerprint(),
        version,
        spec.ram.spec().n_states,
        7,
    )
}

/// A bridge of `fleet` with `cfg`, listening on a free loopback port, and a peer session
/// (the operator's or the learner's side) connected to it.
pub async fn bridge_and_peer(fleet: &str, cfg: BridgeConfig) -> (Bridge, zenoh::Session) {
    let endpoint = format!("tcp/127.0.0.1:{}", free_port().unwrap());
    let zargs = ZenohArgs {
        fleet: fleet.into(),
        listen: vec![endpoint.clone()],
        ..ZenohArgs::default()
    };
    let bridge = Bridge::start(cfg, &zargs, Duration::ZERO).await.unwrap();
    (bridge, peer_of(fleet, endpoint).await)
}

/// A peer session of `fleet` connected to `endpoint` (the operator's or the learner's side
/// of a bridge listening there).
pub async fn peer_of(fleet: &str, endpoint: String) -> zenoh::Session {
    ZenohArgs {
        fleet: fleet.into(),
        connect: vec![endpoint],
        mode: Some(Mode::Peer),
        ..ZenohArgs::default()
    }
    .open()
    .await
    .unwrap()
}
