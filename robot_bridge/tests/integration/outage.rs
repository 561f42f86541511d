//! Outage: the learner is SIGKILLed for 10 s while the bridge (a real `robot-bridge`
//! process on the virtual robot) keeps acting, then a new learner resumes from the
//! checkpoint. Every real transition the bridge made must end up in the model exactly once.
//!
//! Real processes on 127.0.0.1: the test's own Zenoh session is the router (free port,
//! multicast off), the learner, a short sim worker (for the first policy) and the bridge
//! connect to it as clients. Every child is killed on drop.
//!
//! The `learner` and `sim-worker` binaries are taken from the bridge's target directory
//! (`cargo build --release -p learner -p sim` builds them; the workspace test run does).

use keyexprs::runtime::{free_port, ChildProc, ZenohArgs};
use keyexprs::BridgeStats;
use keyexprs::{FleetKeys, Role};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Waits (bounded) for `child`'s exit and returns the last line of its stdout as JSON.
fn finish(child: &mut ChildProc, within: Duration) -> serde_json::Value {
    assert!(
        child.wait_or_kill(within).is_some(),
        "{} did not exit in {within:?}",
        child.name
    );
    let lines = child.stdout_lines();
    let last = lines
        .last()
        .unwrap_or_else(|| panic!("{} printed nothing", child.name));
    serde_json::from_str(last).unwrap()
}

/// Spawns `exe args...` with its output in `<dir>/<name>.out` and `<dir>/<name>.log`.
/// `exe`, a client of the router at `endpoint` in `fleet`, with `args` after.
fn spawn(
    name: &str,
    exe: &Path,
    (fleet, endpoint): (&str, &str),
    args: &[&str],
    dir: &Path,
) -> ChildProc {
    let mut all = ZenohArgs::client_of(fleet, endpoint).to_cli();
    all.extend(args.iter().map(|a| a.to_string()));
    ChildProc::spawn(name, exe, &all, dir).unwrap()
}

fn sibling_binary(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_BIN_EXE_robot-bridge"))
        .parent()
        .unwrap();
    let p = dir.join(name);
    assert!(
        p.exists(),
        "{} missing: build it with `cargo build --release -p learner -p sim`",
        p.display()
    );
    p
}

fn learner(name: &str, fleet: &str, endpoint: &str, ckpt: &Path, dir: &Path) -> ChildProc {
    let ckpt = ckpt.display().to_string();
    spawn(
        name,
        &sibling_binary("learner"),
        (fleet, endpoint),
        &[
            "--env",
            "snake",
            "--publish-interval-ms",
            "100",
            "--ack-interval-ms",
            "200",
            "--checkpoint",
            &ckpt,
        ],
        dir,
    )
}

#[tokio::test(flavor = "multi_thread")]
async fn learner_outage_loses_nothing_and_counts_nothing_twice() {
    let fleet = "outage";
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("bridge-outage");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let endpoint = format!("tcp/127.0.0.1:{}", free_port().unwrap());
    let router = ZenohArgs::router_on(fleet, &endpoint).open().await.unwrap();
    let keys = FleetKeys::new(fleet).unwrap();
    let latest: Arc<Mutex<Option<BridgeStats>>> = Arc::default();
    let _stats = {
        let latest = latest.clone();
        router
            .declare_subscriber(keys.stats(Role::Robot, "pi").unwrap())
            .callback(move |s| {
                if let Ok(st) = serde_json::from_slice::<BridgeStats>(&s.payload().to_bytes()) {
                    *latest.lock().unwrap() = Some(st);
                }
            })
            .await
            .unwrap()
    };
    let transitions_now = || {
        latest
            .lock()
            .unwrap()
            .as_ref()
            .map_or(0, |s| s.worker.transitions)
    };

    let ckpt = dir.join("learner.ckpt");
    let first = learner("learner1", fleet, &endpoint, &ckpt, &dir);
    let mut worker = spawn(
        "worker",
        &sibling_binary("sim-worker"),
        (fleet, &endpoint),
        &[
            "--env",
            "snake",
            "--envs",
            "1",
            "--rate",
            "30",
            "--duration",
            "3",
            "--id",
            "w0",
        ],
        &dir,
    );
    finish(&mut worker, Duration::from_secs(30));

    let cfg = dir.join("bridge.json");
    std::fs::write(
        &cfg,
        format!(
            r#"{{"id":"pi","policy_max_age_s":60,"stats_interval_ms":100,"resend_after_ms":1000,
                "journal":{{"dir":{:?}}},"hardware":{{"virtual":{{"speedup":20.0}}}}}}"#,
            dir.join("journal")
        ),
    )
    .unwrap();
    let mut bridge = spawn(
        "bridge",
        Path::new(env!("CARGO_BIN_EXE_robot-bridge")),
        (fleet, &endpoint),
        &[
            "--config",
            &cfg.display().to_string(),
            "--drain-ms",
            "10000",
        ],
        &dir,
    );
    let deadline = Instant::now() + Duration::from_secs(20);
    while transitions_now() < 20 {
        assert!(Instant::now() < deadline, "the bridge made no transitions");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    first.signal(libc::SIGKILL);
    let at_kill = transitions_now();
    tokio::time::sleep(Duration::from_secs(10)).await;
    let before_restart = transitions_now();
    let mut second = learner("learner2", fleet, &endpoint, &ckpt, &dir);
    tokio::time::sleep(Duration::from_secs(6)).await;
    bridge.signal(libc::SIGTERM);
    let b = finish(&mut bridge, Duration::from_secs(30));
    second.signal(libc::SIGTERM);
    let l = finish(&mut second, Duration::from_secs(30));

    let made = b["transitions"].as_u64().unwrap();
    let in_model = l["real_transitions"].as_u64().unwrap();
    println!(
        "bridge made {made} real transitions ({} during the outage), resent {} batches; \
         the model holds {in_model} real transitions, {} duplicates dropped",
        before_restart - at_kill,
        b["batches_resent"],
        l["duplicates"]
    );
    assert!(
        before_restart > at_kill + 20,
        "the bridge kept acting during the outage"
    );
    assert_eq!(b["journal"]["unacked_transitions"], 0, "{b}");
    assert_eq!(b["acked_transitions"].as_u64(), Some(made));
    assert_eq!(in_model, made, "lost or double-counted: {l}");
    assert_eq!(l["per_worker"]["pi"].as_u64(), Some(made));
    assert!(b["batches_resent"].as_u64().unwrap() > 0);
    router.close().await.unwrap();
    let _ = std::fs::remove_dir_all(&dir);
}
