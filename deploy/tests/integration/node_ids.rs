//! One node id, one node: a sim worker, or a robot bridge, started under an id that a live
//! node of the fleet already holds refuses to start with a message that names it, once the
//! claim's grace has passed; an id whose holder was killed is free again at once. Real
//! processes on 127.0.0.1.

use crate::common;

use common::Cluster;
use keyexprs::runtime::ID_CLAIM_GRACE;
use keyexprs::Role;
use std::time::Duration;

#[tokio::test(flavor = "multi_thread")]
async fn a_second_node_under_a_held_id_refuses_and_a_killed_holder_frees_it() {
    let c = Cluster::new("node-ids").await;
    let mut first = c.worker("w0", 0, "100", &[]);
    c.wait_alive(Role::Sim, "w0", Duration::from_secs(20)).await;

    // A second sim worker, and a robot, each under the id w0.
    let config = c.dir.join("robot-w0.json");
    let json = serde_json::json!({ "id": "w0", "journal": { "dir": c.dir.join("state") } });
    std::fs::write(&config, json.to_string()).unwrap();
    let mut twins = [
        c.spawn(
            "w0-twin",
            &["sim-worker"],
            &["--id", "w0", "--seed", "1", "--rate", "100"],
        ),
        c.spawn(
            "robot-w0",
            &["robot-bridge"],
            &["--config", &config.display().to_string()],
        ),
    ];
    for twin in &mut twins {
        let status = twin.wait_or_kill(ID_CLAIM_GRACE + Duration::from_secs(20));
        let log = std::fs::read_to_string(c.dir.join(format!("{}.log", twin.name))).unwrap();
        assert!(
            status.is_some_and(|s| !s.success()),
            "{} ran beside the holder of its id ({status:?}): {log}",
            twin.name
        );
        assert!(
            log.contains("node id \"w0\" is already in use") && log.contains("alive/sim/w0"),
            "{}: {log}",
            twin.name
        );
    }
    assert!(first.exited().is_none(), "the holder of w0 went down");

    // SIGKILL closes the holder's link: its id is free for a restart at once.
    first.kill();
    let _again = c.worker("w0", 0, "100", &[]);
    c.wait_alive(Role::Sim, "w0", Duration::from_secs(5)).await;
}
