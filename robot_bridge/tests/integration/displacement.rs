//! The robot's transitions carry the body's displacement over each primitive (schema 2), as
//! the learner receives them from a real in-process bridge on the virtual robot.

use crate::common::{bridge_and_peer, config, policy};
use keyexprs::{decode, FleetKeys, Source, TransitionBatch};
use std::time::Duration;

#[tokio::test(flavor = "multi_thread")]
async fn real_transitions_carry_the_displacement() {
    let fleet = "displacement";
    let cfg = config("displacement");
    let id = cfg.id.clone();
    let (bridge, learner_side) = bridge_and_peer(fleet, cfg).await;
    let keys = FleetKeys::new(fleet).unwrap();
    let sub = learner_side
        .declare_subscriber(keys.transitions(Source::Real, &id).unwrap())
        .await
        .unwrap();
    bridge.inputs().offer_policy(policy(fleet, 1));
    let mut seen = Vec::new();
    while seen.len() < 3 {
        let sample = tokio::time::timeout(Duration::from_secs(20), sub.recv_async())
            .await
            .expect("no real transition within 20 s")
            .unwrap();
        let bytes = sample.payload().to_bytes();
        let batch: TransitionBatch = decode(&bytes).unwrap();
        seen.extend(batch.transitions.iter());
    }
    let spec = sim::config::SimConfig::default().task().spec();
    for t in &seen {
        t.validate(spec.ram.spec()).unwrap();
        let d = t
            .displacement
            .expect("the bridge measures the displacement");
        // The fastest straight primitive from the start cell, far from the walls: the body
        // moves forward, barely sideways, and touches no wall.
        assert!(d.forward_m > 0.02, "{d:?}");
        assert!(d.lateral_m.abs() < d.forward_m, "{d:?}");
        assert!(!d.wall_contact, "{d:?}");
    }
    bridge.shutdown().await.unwrap();
    learner_side.close().await.unwrap();
}
