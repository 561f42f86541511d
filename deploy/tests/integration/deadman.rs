//! The dead-man permit: a robot acts only on a policy the learner issued within the bridge's
//! `policy_max_age_s` (5 s). Real processes: a learner on the snake MDP, a sim worker that
//! gets the first policy made, and a robot bridge on the virtual robot.
//! - A learner left idle for 60 s (no transitions at all: the robot is e-stopped and the
//!   worker gone) keeps re-issuing its policy, so the robot moves again once released.
//! - A learner that stops issuing (SIGSTOP: its sessions and liveliness stay up) stops the
//!   robot within the limit; it moves again when the learner resumes.

use crate::common;

use common::robot::{bridge, next_stats, robot_config, wait_stats, Samples};
use common::Cluster;
use keyexprs::runtime::ChildProc;
use keyexprs::{Role, SafetyState};
use std::time::{Duration, Instant};

/// The bridge's default permit, which these tests rely on.
const PERMIT: Duration = Duration::from_secs(5);

/// A learner on the snake MDP, a worker until the robot acts, and the robot; returns the
/// learner, the robot and a subscriber on the robot's stats once the robot acts.
async fn robot_acting(c: &Cluster) -> (ChildProc, ChildProc, Samples) {
    let (config, stats) = robot_config(c).await;
    let learner = c.learner("learner", &["--env", "snake"]);
    c.wait_alive(Role::Learner, "learner", Duration::from_secs(20))
        .await;
    let mut worker = c.worker("w0", 0, "10", &["--env", "snake"]);
    let robot = bridge(c, &config);
    let acting = wait_stats(&stats, Duration::from_secs(60), |s| {
        s.safety == SafetyState::Acting && s.max_duty_commanded > 0.0
    })
    .await;
    // Its stats carry the pose it acts on, fresh (`snakectl dashboard` draws it on the map).
    let pose = acting.pose.expect("no pose in an acting robot's stats");
    assert!(
        pose.is_finite() && acting.pose_age_s < 1.0,
        "{pose:?}, {} s old",
        acting.pose_age_s
    );
    assert!(worker.stop(Duration::from_secs(15)).is_some());
    (learner, robot, stats)
}

#[test]
fn the_permit_is_the_bridges_default() {
    let default = robot_bridge::BridgeConfig::default().policy_max_age_s;
    assert_eq!(Duration::from_secs_f64(default), PERMIT);
}

#[tokio::test(flavor = "multi_thread")]
async fn a_robot_moves_again_after_its_learner_sat_idle_for_a_minute() {
    let c = Cluster::new("deadman-idle").await;
    let (mut learner, mut robot, stats) = robot_acting(&c).await;
    robot.signal(libc::SIGUSR1);
    wait_stats(&stats, Duration::from_secs(10), |s| s.safety.is_estop()).await;
    // What the last primitive before the e-stop taught the learner has settled by now.
    tokio::time::sleep(Duration::from_secs(1)).await;
    let paused = next_stats(&stats, Duration::from_secs(5)).await;
    // A minute without a single transition: the learner makes no new policy, only
    // re-issues the one it has; the held policy never ages past the permit.
    let until = Instant::now() + Duration::from_secs(60);
    let mut oldest = 0f64;
    while Instant::now() < until {
        let s = next_stats(&stats, Duration::from_secs(5)).await;
        assert!(s.safety.is_estop(), "{:?} during the pause", s.safety);
        oldest = oldest.max(s.policy_age_s);
    }
    assert!(
        oldest < PERMIT.as_secs_f64() / 2.0,
        "the held policy got {oldest} s old while the learner sat idle"
    );
    let before = next_stats(&stats, Duration::from_secs(5)).await;
    assert_eq!(
        (before.worker.policy_version, before.worker.transitions),
        (paused.worker.policy_version, paused.worker.transitions),
        "a new policy or transition during the pause: the learner was not idle"
    );
    robot.signal(libc::SIGUSR2);
    wait_stats(&stats, Duration::from_secs(10), |s| {
        s.safety == SafetyState::Acting && s.worker.transitions > before.worker.transitions
    })
    .await;
    assert!(learner.stop(Duration::from_secs(15)).is_some());
    robot.terminate();
    let _ = robot.wait_or_kill(Duration::from_secs(15));
}

#[tokio::test(flavor = "multi_thread")]
async fn a_learner_that_stops_issuing_stops_the_robot_within_the_permit() {
    let c = Cluster::new("deadman-stop").await;
    let (mut learner, mut robot, stats) = robot_acting(&c).await;
    learner.signal(libc::SIGSTOP);
    let stopped = Instant::now();
    let s = wait_stats(&stats, PERMIT * 3, |s| s.safety != SafetyState::Acting).await;
    let took = stopped.elapsed();
    assert_eq!(s.safety, SafetyState::StalePolicy, "{s:?}");
    // Issued at most one re-issue interval (1 s) before the SIGSTOP, plus a stats period.
    assert!(
        took <= PERMIT + Duration::from_millis(500),
        "the robot acted {took:?} after its learner froze"
    );
    assert!(
        took >= PERMIT - Duration::from_millis(1_200),
        "stopped after {took:?}: before the permit ran out"
    );
    learner.signal(libc::SIGCONT);
    wait_stats(&stats, Duration::from_secs(15), |s| {
        s.safety == SafetyState::Acting
    })
    .await;
    assert!(learner.stop(Duration::from_secs(15)).is_some());
    robot.terminate();
    let _ = robot.wait_or_kill(Duration::from_secs(15));
}
