//! The access-control list `snakectl acl` writes, with throwaway credentials made at run
//! time: a real `snakectl router` process, a real learner and sim worker, and sessions of
//! every node of the roster in the test. What a node may not put never arrives; the same
//! payloads from a node that may put them do. What a node may put on its own key but that
//! claims another sender is refused by the learner (`key_mismatch`).

use crate::common;

use common::acl::{
    count_received, forged, forged_policy, instantiate, put_controls, put_forged_batch,
    start_learner_and_worker, stop_and_check_the_learner, worker_versions, Lab, FORGED_TRANSITIONS,
};
use common::{snake_policy, Cluster};
use keyexprs::runtime::{Mode, ZenohArgs};
use keyexprs::{encode, EStop, FleetKeys, PoseMsg, SafetyState, Source, SCHEMA_VERSION};
use robot_bridge::config::PoseSourceKind;
use robot_bridge::{Bridge, BridgeConfig};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

const FLEET: &str = "acl";

async fn session_as(endpoint: &str, user: &str, password: &str) -> zenoh::Session {
    try_session_as(endpoint, user, password).await.unwrap()
}

async fn try_session_as(
    endpoint: &str,
    user: &str,
    password: &str,
) -> zenoh::Result<zenoh::Session> {
    let args = ZenohArgs {
        fleet: FLEET.into(),
        connect: vec![endpoint.into()],
        mode: Some(Mode::Client),
        ..ZenohArgs::default()
    };
    let mut c = args.config()?;
    c.insert_json5("transport/auth/usrpwd/user", &format!("{user:?}"))?;
    c.insert_json5("transport/auth/usrpwd/password", &format!("{password:?}"))?;
    // A node waits for ever for a router that accepts it (ZenohArgs): a refused identity
    // must give up, within the caller's bound, to be seen refused.
    c.insert_json5("connect/timeout_ms", "3000")?;
    zenoh::open(c).await
}

/// The shipped client config for node `user` of the lab, written to `<dir>/<user>.json5`.
fn client_config(rig: &Lab, user: &str) -> PathBuf {
    let out = rig.dir.join(format!("{user}.json5"));
    instantiate(
        "acl/client.json5",
        &[
            ("ROUTER_HOST:7447", &format!("127.0.0.1:{}", rig.port)),
            ("\"USER\"", &format!("{user:?}")),
            ("PASSWORD", rig.creds.password(user)),
        ],
        &out,
    );
    out
}

#[tokio::test(flavor = "multi_thread")]
async fn the_acl_keeps_each_node_to_its_own_keys() {
    let rig = Lab::new("tcp", "acl");
    let (creds, endpoint) = (&rig.creds, rig.endpoint.clone());
    let (learner_cfg, w0_cfg) = (client_config(&rig, "learner"), client_config(&rig, "w0"));
    let _router = rig.start_router(FLEET, &[]);

    let watcher = session_as(&endpoint, "watcher", creds.password("watcher")).await;
    let c = Cluster::around(FLEET, endpoint.clone(), watcher);
    // The watcher may read: it sees the learner's policies through policy/latest.
    let (mut learner, mut w0) = start_learner_and_worker(&c, &learner_cfg, &w0_cfg).await;

    // Wrong or missing credentials: no session at all.
    for (user, pw) in [("control", "not-the-password"), ("nobody", "x")] {
        let opened =
            tokio::time::timeout(Duration::from_secs(10), try_session_as(&endpoint, user, pw))
                .await;
        assert!(
            !matches!(opened, Ok(Ok(_))),
            "{user} opened a session with a wrong password"
        );
    }

    let keys = FleetKeys::new(FLEET).unwrap();
    let control = session_as(&endpoint, "control", creds.password("control")).await;
    let robot = session_as(&endpoint, "pi", creds.password("pi")).await;
    let operator = session_as(&endpoint, "operator", creds.password("operator")).await;
    let robot_sub = robot.declare_subscriber(keys.all_estops()).await.unwrap();
    // Another session: a session's own puts reach its own subscribers without the router.
    let watcher2 = session_as(&endpoint, "watcher", creds.password("watcher")).await;
    let watcher_sub = watcher2
        .declare_subscriber(keys.all_estops())
        .await
        .unwrap();
    // The robot's acks: the robot is handed them, a sim worker is not.
    let robot_acks = robot.declare_subscriber(keys.ack("pi").unwrap()).await;
    let spy_acks = control.declare_subscriber(keys.ack("pi").unwrap()).await;
    // A fresh client drops puts until the router has told it who subscribes.
    tokio::time::sleep(Duration::from_millis(500)).await;

    let forbidden = 1_000_000_000;
    // A watcher and a sim worker try to publish a policy; a watcher tries sim transitions;
    // a sim worker tries real ones, on the robot's key.
    c.session
        .put(keys.policy(), forged_policy(FLEET, forbidden))
        .await
        .unwrap();
    control
        .put(keys.policy(), forged_policy(FLEET, forbidden + 1))
        .await
        .unwrap();
    put_forged_batch(&c.session, FLEET, Source::Sim, "intruder").await;
    put_forged_batch(&control, FLEET, Source::Real, "intruder2").await;
    // On its own key, where the list lets it put: a batch that says it is real, one that
    // names the robot, and one whose low_water is u64::MAX.
    let own_key = keys.transitions(Source::Sim, "control").unwrap();
    let mut spoof = forged(FLEET, Source::Sim, "control");
    spoof.source = Source::Real;
    let impersonation = forged(FLEET, Source::Real, "pi");
    let mut low_water_max = forged(FLEET, Source::Sim, "control");
    (low_water_max.run_id, low_water_max.low_water) = (2, u64::MAX);
    for b in [spoof, impersonation, low_water_max] {
        control.put(&own_key, encode(&b).unwrap()).await.unwrap();
    }
    // The robot's own batch, which the learner acknowledges on ack/pi.
    put_forged_batch(&robot, FLEET, Source::Real, "pi").await;

    // The e-stop reaches a robot only, and only from an operator on its own key.
    let estop = serde_json::to_vec(&EStop::command(true, "test", "acl test")).unwrap();
    control
        .put(keys.estop("control").unwrap(), estop.clone())
        .await
        .unwrap();
    c.session
        .put(keys.estop("test").unwrap(), estop.clone())
        .await
        .unwrap();
    // The operator on another operator's key: it may not speak for them.
    operator
        .put(keys.estop("alice").unwrap(), estop.clone())
        .await
        .unwrap();
    assert_eq!(
        count_received(&robot_sub, Duration::from_millis(1000)).await,
        0,
        "an e-stop from a non-operator, or on another operator's key, reached the robot"
    );
    operator
        .put(keys.estop("operator").unwrap(), estop)
        .await
        .unwrap();
    assert_eq!(
        count_received(&robot_sub, Duration::from_millis(1000)).await,
        1
    );
    assert_eq!(
        count_received(&watcher_sub, Duration::ZERO).await,
        0,
        "a watcher read the e-stop"
    );
    // The learner acknowledged the robot's batch (ack interval 200 ms): to the robot only.
    let robot_acks = robot_acks.unwrap();
    assert!(count_received(&robot_acks, Duration::from_millis(1000)).await >= 1);
    if let Ok(spy) = &spy_acks {
        assert_eq!(
            count_received(spy, Duration::ZERO).await,
            0,
            "a sim worker read the robot's acks"
        );
    }

    // Controls: the same payloads from the nodes that may put them do arrive.
    let learner_user = session_as(&endpoint, "learner", creds.password("learner")).await;
    put_controls(&c, &control, &learner_user).await;
    let versions = worker_versions(&c, "w0");
    assert!(
        !versions.contains(&forbidden) && !versions.contains(&(forbidden + 1)),
        "an unauthorised policy reached the worker: {versions:?}"
    );

    let real = FORGED_TRANSITIONS as u64;
    let l = stop_and_check_the_learner(&c, &mut learner, &mut w0, &["intruder", "intruder2"], real);
    // The robot's transitions are its own batch alone: the spoof and the impersonation
    // folded nothing, and are counted.
    assert_eq!(l["per_worker"]["pi"].as_u64(), Some(real));
    assert_eq!(l["rejected"]["key_mismatch"], 2, "{}", l["rejected"]);
    assert_eq!(l["rejected"]["invalid"], 1, "{}", l["rejected"]);
    let _ = std::fs::remove_dir_all(&rig.dir);
}

/// Puts a pose on `pose/pi` from `session` every 20 ms for `how_long`; returns whether the
/// bridge was ever acting meanwhile.
async fn feed_poses(session: &zenoh::Session, bridge: &Bridge, how_long: Duration) -> bool {
    let key = FleetKeys::new(FLEET).unwrap().pose("pi").unwrap();
    let pose = serde_json::to_vec(&PoseMsg {
        schema_version: SCHEMA_VERSION,
        x: 0.75,
        y: 0.75,
        theta: 0.0,
    })
    .unwrap();
    let (start, mut acted) = (Instant::now(), false);
    while start.elapsed() < how_long {
        session.put(&key, pose.clone()).await.unwrap();
        tokio::time::sleep(Duration::from_millis(20)).await;
        acted |= bridge.status().safety.state == SafetyState::Acting;
    }
    acted
}

#[tokio::test(flavor = "multi_thread")]
async fn only_the_pose_role_moves_the_robot() {
    let rig = Lab::new("tcp", "acl-pose");
    let endpoint = rig.endpoint.clone();
    let robot_cfg = client_config(&rig, "pi");
    let _router = rig.start_router(FLEET, &[]);
    let mut cfg = BridgeConfig {
        pose: PoseSourceKind::Zenoh,
        // One policy, offered once below: its permit must outlast the test.
        policy_max_age_s: 60.0,
        ..BridgeConfig::default()
    };
    cfg.journal.dir = rig.dir.join("journal");
    let zenoh = ZenohArgs {
        fleet: FLEET.into(),
        zenoh_config: Some(robot_cfg),
        ..ZenohArgs::default()
    };
    let bridge = Bridge::start(cfg, &zenoh, Duration::ZERO).await.unwrap();
    bridge.inputs().offer_policy(snake_policy(FLEET, 1));
    let session = |user: &'static str| session_as(&endpoint, user, rig.creds.password(user));
    let intruders = [session("control").await, session("watcher").await];
    let (operator, mocap) = (session("operator").await, session("mocap").await);
    tokio::time::sleep(Duration::from_millis(500)).await;

    for (who, s) in [
        ("sim", &intruders[0]),
        ("watcher", &intruders[1]),
        ("operator", &operator),
    ] {
        let acted = feed_poses(s, &bridge, Duration::from_millis(600)).await;
        assert!(!acted, "a pose from the {who} moved the robot");
        assert!(
            bridge.inputs().latest_pose().is_none(),
            "the {who}'s pose arrived"
        );
    }
    assert_eq!(bridge.status().safety.state, SafetyState::LostPose);
    assert!(
        feed_poses(&mocap, &bridge, Duration::from_secs(3)).await,
        "the motion-capture node's poses never moved the robot: the test proves nothing"
    );
    bridge.shutdown().await.unwrap();
    let _ = std::fs::remove_dir_all(Path::new(&rig.dir));
}
