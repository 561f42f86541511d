//! The shipped access-control config (deploy/acl/router.json5) with throwaway credentials made
//! at run time: a real `snakectl router` process, a real learner and sim worker, and sessions
//! of every role in the test. What a role may not put never arrives; the same payloads from
//! a role that may put them do.

mod common;

use common::acl::{
    count_received, forged_policy, instantiate, put_controls, put_forged_batch,
    start_learner_and_worker, stop_and_check_the_learner, worker_versions, Lab,
};
use common::Cluster;
use keyexprs::runtime::{Mode, ZenohArgs};
use keyexprs::{EStop, FleetKeys, Source, SCHEMA_VERSION};
use std::time::Duration;

const FLEET: &str = "acl";
async fn session_as(endpoint: &str, user: &str, password: &str) -> zenoh::Result<zenoh::Session> {
    let args = ZenohArgs {
        fleet: FLEET.into(),
        connect: vec![endpoint.into()],
        mode: Some(Mode::Client),
        ..ZenohArgs::default()
    };
    let mut c = args.config()?;
    c.insert_json5("transport/auth/usrpwd/user", &format!("{user:?}"))?;
    c.insert_json5("transport/auth/usrpwd/password", &format!("{password:?}"))?;
    zenoh::open(c).await
}

#[tokio::test(flavor = "multi_thread")]
async fn the_acl_keeps_unauthorised_puts_from_workers_and_the_learner() {
    let rig = Lab::new("tcp", "acl");
    let (creds, port) = (&rig.creds, rig.port);
    let (endpoint, dir) = (rig.endpoint.clone(), rig.dir.clone());
    for role in ["learner", "sim"] {
        instantiate(
            "acl/client.json5",
            &[
                ("ROUTER_HOST:7447", &format!("127.0.0.1:{port}")),
                ("\"USER\"", &format!("{role:?}")),
                ("PASSWORD", creds.password(role)),
            ],
            &dir.join(format!("{role}.json5")),
        );
    }
    let _router = rig.start_router("acl/router.json5", &[]);

    let watcher = session_as(&endpoint, "watcher", creds.password("watcher"))
        .await
        .unwrap();
    let c = Cluster::around(FLEET, endpoint.clone(), watcher);
    let cfg = |role: &str| dir.join(format!("{role}.json5"));
    // The watcher may read: it sees the learner's policies through policy/latest.
    let (mut learner, mut w0) = start_learner_and_worker(&c, &cfg("learner"), &cfg("sim")).await;

    // Wrong or missing credentials: no session at all.
    for (user, pw) in [("sim", "not-the-password"), ("nobody", "x")] {
        let opened =
            tokio::time::timeout(Duration::from_secs(10), session_as(&endpoint, user, pw)).await;
        assert!(
            !matches!(opened, Ok(Ok(_))),
            "{user} opened a session with a wrong password"
        );
    }

    let keys = FleetKeys::new(FLEET).unwrap();
    let sim = session_as(&endpoint, "sim", creds.password("sim"))
        .await
        .unwrap();
    let forbidden = 1_000_000_000;
    // A watcher and a sim worker try to publish a policy; a watcher tries sim transitions;
    // a sim worker tries real ones.
    c.session
        .put(keys.policy(), forged_policy(FLEET, forbidden))
        .await
        .unwrap();
    sim.put(keys.policy(), forged_policy(FLEET, forbidden + 1))
        .await
        .unwrap();
    put_forged_batch(&c.session, FLEET, Source::Sim, "intruder").await;
    put_forged_batch(&sim, FLEET, Source::Real, "intruder2").await;

    // The e-stop reaches a robot only, and only from an operator.
    let robot = session_as(&endpoint, "robot", creds.password("robot"))
        .await
        .unwrap();
    let operator = session_as(&endpoint, "operator", creds.password("operator"))
        .await
        .unwrap();
    let robot_sub = robot.declare_subscriber(keys.estop()).await.unwrap();
    // Another session: a session's own puts reach its own subscribers without the router.
    let watcher2 = session_as(&endpoint, "watcher", creds.password("watcher"))
        .await
        .unwrap();
    let watcher_sub = watcher2.declare_subscriber(keys.estop()).await.unwrap();
    tokio::time::sleep(Duration::from_millis(500)).await;
    let estop = serde_json::to_vec(&EStop {
        schema_version: SCHEMA_VERSION,
        engage: true,
        reason: "acl test".into(),
    })
    .unwrap();
    sim.put(keys.estop(), estop.clone()).await.unwrap();
    c.session.put(keys.estop(), estop.clone()).await.unwrap();
    assert_eq!(
        count_received(&robot_sub, Duration::from_millis(1000)).await,
        0,
        "an e-stop from a non-operator reached the robot"
    );
    operator.put(keys.estop(), estop).await.unwrap();
    assert_eq!(
        count_received(&robot_sub, Duration::from_millis(1000)).await,
        1
    );
    assert_eq!(
        count_received(&watcher_sub, Duration::ZERO).await,
        0,
        "a watcher read the e-stop"
    );

    // Controls: the same payloads from the roles that may put them do arrive.
    let learner_user = session_as(&endpoint, "learner", creds.password("learner"))
        .await
        .unwrap();
    put_controls(&c, &sim, &learner_user).await;
    let versions = worker_versions(&c, "w0");
    assert!(
        !versions.contains(&forbidden) && !versions.contains(&(forbidden + 1)),
        "an unauthorised policy reached the worker: {versions:?}"
    );

    stop_and_check_the_learner(&c, &mut learner, &mut w0, &["intruder", "intruder2"]);
    let _ = std::fs::remove_dir_all(&dir);
}
