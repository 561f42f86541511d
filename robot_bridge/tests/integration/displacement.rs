//! The robot's transitions carry the body's displacement over each primitive (schema 2), as
//! the learner receives them from a real in-process bridge on the virtual robot, measured
//! as the sim measures it: over the hold, after the primitive's settle.

use crate::common::{bridge_and_peer, config, policy};
use agents::model::{Displacement, Transition};
use keyexprs::{decode, FleetKeys, Source, TransitionBatch};
use rand::SeedableRng;
use robot_bridge::config::HardwareConfig;
use robot_bridge::hardware::RealityGap;
use robot_bridge::BridgeConfig;
use sim::config::SimConfig;
use sim::mdp::{start_pose, MultiSnakeMdp};
use std::time::Duration;

/// The first `n` real transitions from a bridge of `fleet` with `cfg`, acting the constant
/// policy of [`policy`].
async fn first_transitions(fleet: &str, cfg: BridgeConfig, n: usize) -> Vec<Transition> {
    let id = cfg.id.clone();
    let (bridge, learner_side) = bridge_and_peer(fleet, cfg).await;
    let keys = FleetKeys::new(fleet).unwrap();
    let sub = learner_side
        .declare_subscriber(keys.transitions(Source::Real, &id).unwrap())
        .await
        .unwrap();
    bridge.inputs().offer_policy(policy(fleet, 1));
    let mut seen = Vec::new();
    while seen.len() < n {
        let sample = tokio::time::timeout(Duration::from_secs(20), sub.recv_async())
            .await
            .expect("no real transition within 20 s")
            .unwrap();
        let bytes = sample.payload().to_bytes();
        let batch: TransitionBatch = decode(&bytes).unwrap();
        seen.extend(batch.transitions.iter());
    }
    bridge.shutdown().await.unwrap();
    learner_side.close().await.unwrap();
    seen.truncate(n);
    seen
}

/// With the default settle before each primitive, the virtual robot without a reality gap measures the
/// sim MDP's relocation for the same primitive from the same pose: from the pose at the end
/// of the settle, not from the one the primitive began at.
#[tokio::test(flavor = "multi_thread")]
async fn the_bridge_measures_the_relocation_after_the_settle_as_the_sim_does() {
    let name = "settle";
    let sim = SimConfig::default();
    assert!(sim.mdp.primitives.settle_s > 0.0, "the default settles");
    let mut cfg = config(name);
    let seed = 5;
    // (uncapped: the sim drives the full amplitude)
    cfg.max_duty = 1.0;
    let HardwareConfig::Virtual(v) = &mut cfg.hardware else {
        panic!("the test config runs the virtual robot");
    };
    v.gap = RealityGap::NONE;
    v.seed = seed;
    v.speedup = 10.0;
    let robot = first_transitions(name, cfg, 1).await[0]
        .displacement
        .expect("the bridge measures the displacement");
    // The sim: one snake where the virtual robot starts, the policy's primitive.
    let pose = start_pose(
        &sim,
        sim.terrain.cell_m,
        &mut rand_chacha::ChaCha8Rng::seed_from_u64(seed),
    );
    let held = |settle_s: f64| {
        let mut c = sim.clone();
        c.mdp.primitives.settle_s = settle_s;
        let mut mdp = MultiSnakeMdp::new(c, 0, 1).unwrap();
        mdp.place(0, pose);
        mdp.step(&[7])[0].transition.displacement.unwrap()
    };
    let (settled, unsettled) = (held(sim.mdp.primitives.settle_s), held(0.0));
    let gap = |a: &Displacement, b: &Displacement| {
        ((a.forward_m - b.forward_m).abs() + (a.lateral_m - b.lateral_m).abs()) as f64
            + (a.turn_rad - b.turn_rad).abs() as f64 * 0.1
    };
    // The settle changes what is measured, by more than the tolerance...
    assert!(
        gap(&settled, &unsettled) > 5e-3,
        "{settled:?} {unsettled:?}"
    );
    // ...and the robot measures what the sim does.
    assert!(
        gap(&robot, &settled) < 1e-4,
        "robot {robot:?} sim {settled:?}"
    );
}

#[tokio::test(flavor = "multi_thread")]
async fn real_transitions_carry_the_displacement() {
    let spec = SimConfig::default().task().spec();
    for t in first_transitions("displacement", config("displacement"), 3).await {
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
}
