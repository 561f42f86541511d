//! Start in any order: a learner, a sim worker and the robot bridge (virtual robot), all
//! started before their router, wait for it without exiting or spinning, say that they
//! wait, and learn together once it is up. Real processes on 127.0.0.1.

use crate::common;

use common::robot::{bridge, robot_config_file, robot_stats, wait_stats};
use common::Cluster;
use keyexprs::runtime::{free_port, ChildProc, ZenohArgs};
use keyexprs::SafetyState;
use std::time::{Duration, Instant};

/// The CPU time (user + system) `child` has used so far, from `/proc/<pid>/stat`.
fn cpu_time(child: &ChildProc) -> Duration {
    let stat = std::fs::read_to_string(format!("/proc/{}/stat", child.pid())).unwrap();
    // The fields after the command name, which ends with the last ')'.
    let fields: Vec<&str> = stat[stat.rfind(')').unwrap() + 2..].split(' ').collect();
    let ticks: u64 = fields[11].parse::<u64>().unwrap() + fields[12].parse::<u64>().unwrap();
    // SAFETY: sysconf only reads a constant of the system.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) } as u64;
    Duration::from_millis(ticks * 1000 / hz)
}

/// Whether `child`'s log says it is still waiting for a router.
fn says_it_waits(c: &Cluster, child: &ChildProc) -> bool {
    std::fs::read_to_string(c.dir.join(format!("{}.log", child.name)))
        .unwrap_or_default()
        .contains("no router answers yet")
}

#[tokio::test(flavor = "multi_thread")]
async fn nodes_started_before_their_router_wait_for_it_and_then_learn() {
    let fleet = "start-order";
    let endpoint = format!("tcp/127.0.0.1:{}", free_port().unwrap());
    // Until the router is up, the harness holds a session that reaches nobody.
    let alone = ZenohArgs {
        fleet: fleet.into(),
        ..ZenohArgs::default()
    };
    let mut c = Cluster::around(fleet, endpoint.clone(), alone.open().await.unwrap());
    let config = robot_config_file(&c);
    let mut nodes = [
        c.learner("learner", &["--env", "snake"]),
        c.worker("w0", 0, "10", &["--env", "snake"]),
        bridge(&c, &config),
    ];

    // Each says, within its first wait period (plus its start-up), that it still waits.
    let deadline = Instant::now() + Duration::from_secs(30);
    while !nodes.iter().all(|n| says_it_waits(&c, n)) {
        for n in &mut nodes {
            assert!(n.exited().is_none(), "{} exited without a router", n.name);
        }
        assert!(Instant::now() < deadline, "a node never said it waits");
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    // Waiting costs next to nothing: no busy retry loop.
    let before: Vec<Duration> = nodes.iter().map(cpu_time).collect();
    let window = Duration::from_secs(3);
    tokio::time::sleep(window).await;
    for (n, b) in nodes.iter_mut().zip(before) {
        assert!(n.exited().is_none(), "{} exited without a router", n.name);
        let used = cpu_time(n) - b;
        assert!(
            used < window / 10,
            "{} used {used:?} of CPU in {window:?} while waiting",
            n.name
        );
    }

    // The router comes up: the robot acts on the learner's policy, and the learner folds
    // transitions of both the worker and the robot.
    c.session = ZenohArgs::router_on(fleet, &endpoint).open().await.unwrap();
    let stats = robot_stats(&c).await;
    wait_stats(&stats, Duration::from_secs(60), |s| {
        s.safety == SafetyState::Acting && s.worker.transitions > 0
    })
    .await;
    let p = c
        .wait_policy(Duration::from_secs(60), |p| {
            p.sim_transitions > 0 && p.real_transitions > 0
        })
        .await;
    println!(
        "policy v{}: {} sim and {} real transitions",
        p.version, p.sim_transitions, p.real_transitions
    );
    for n in &mut nodes {
        assert!(
            n.stop(Duration::from_secs(15)).is_some(),
            "{} did not stop",
            n.name
        );
    }
}
