//! The e-stop latches across a restart: a real `snakectl robot-bridge` process (virtual
//! robot) acting on a policy, `snakectl estop engage` from an operator, a SIGKILL of the
//! bridge and a new bridge on the same state directory. The new bridge stays vented, and
//! moves again only after `snakectl estop release`.

use crate::common;

use common::robot::{bridge, next_stats, robot_config, wait_stats};
use common::{snake_policy, Cluster};
use keyexprs::{encode, Role, SafetyState};
use std::time::{Duration, Instant};

const FLEET: &str = "estop-latch";

/// `snakectl estop <action> --robot pi`, which must exit 0 within 20 s; its summary.
fn estop(c: &Cluster, action: &str) -> serde_json::Value {
    let mut cli = c.spawn(
        &format!("estop-{action}"),
        &["estop", action],
        &["--robot", "pi", "--by", "tester", "--reason", "latch test"],
    );
    c.finished(&mut cli, Duration::from_secs(20))
}

#[tokio::test(flavor = "multi_thread")]
async fn an_estop_holds_across_a_bridge_restart_until_released() {
    let c = Cluster::new(FLEET).await;
    let (config, stats) = robot_config(&c).await;
    let journal = c.dir.join("state");
    // The policy, re-issued as a learner would (freshly stamped each time).
    let (session, key) = (c.session.clone(), c.keys.policy());
    let publishing = tokio::spawn(async move {
        loop {
            let policy = encode(&snake_policy(FLEET, 1)).unwrap();
            let _ = session.put(&key, policy).await;
            tokio::time::sleep(Duration::from_millis(200)).await;
        }
    });

    let mut pi = bridge(&c, &config);
    c.wait_alive(Role::Robot, "pi", Duration::from_secs(20))
        .await;
    wait_stats(&stats, Duration::from_secs(20), |s| {
        s.safety == SafetyState::Acting
    })
    .await;
    let engaged = estop(&c, "engage");
    assert_eq!(engaged["state"], "estop_remote", "{engaged}");
    assert!(journal.join("estop.latch").exists(), "no latch file");

    pi.kill();
    // What the killed process published is behind us.
    tokio::time::sleep(Duration::from_millis(300)).await;
    while let Ok(Some(_)) = stats.try_recv() {}
    let mut pi = bridge(&c, &config);
    let first = next_stats(&stats, Duration::from_secs(20)).await;
    assert_eq!(first.safety, SafetyState::EstopLatched);
    // Two seconds on a fresh policy: the restarted bridge never moves.
    let until = Instant::now() + Duration::from_secs(2);
    while Instant::now() < until {
        let s = next_stats(&stats, Duration::from_secs(5)).await;
        assert_eq!(s.safety, SafetyState::EstopLatched, "the latch let go");
        assert_eq!(
            s.max_duty_commanded, 0.0,
            "a latched robot commanded its valves"
        );
        assert!(
            s.policy_age_s < 1.0,
            "the bridge holds no fresh policy: the test proves nothing"
        );
    }

    let released = estop(&c, "release");
    assert_ne!(released["state"], "estop_latched", "{released}");
    wait_stats(&stats, Duration::from_secs(10), |s| {
        s.safety == SafetyState::Acting && s.max_duty_commanded > 0.0
    })
    .await;
    assert!(
        !journal.join("estop.latch").exists(),
        "the release left the latch"
    );
    publishing.abort();
    pi.terminate();
    let _ = pi.wait_or_kill(Duration::from_secs(15));
}
