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

use keyexprs::BridgeStats;
use keyexprs::{FleetKeys, Role};
use keyexprs::runtime::ZenohArgs;
use std::path::{Path, PathBuf};
use std::process::{Child, Command};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// A child process, SIGKILLed on drop if still running.
struct Proc(Child);

impl Proc {
    fn spawn(cmd: &mut Command, out: &Path) -> Proc {
        let child = cmd
            .stdout(std::fs::File::create(out).unwrap())
            .stderr(std::fs::File::create(out.with_extension("err")).unwrap())
            .spawn()
            .unwrap_or_else(|e| panic!("spawning {cmd:?}: {e}"));
        Proc(child)
    }

    fn signal(&self, sig: libc::c_int) {
        // SAFETY: kill(2) on a pid this test spawned.
        unsafe { libc::kill(self.0.id() as libc::pid_t, sig) };
    }

    /// Waits (bounded) for the exit and returns the last stdout line as JSON.
    fn finish(mut self, out: &Path, within: Duration) -> serde_json::Value {
        let deadline = Instant::now() + within;
        while self.0.try_wait().unwrap().is_none() {
            assert!(
                Instant::now() < deadline,
                "{out:?} did not exit in {within:?}"
            );
            std::thread::sleep(Duration::from_millis(20));
        }
        let text = std::fs::read_to_string(out).unwrap();
        let last = text
            .lines()
            .last()
            .unwrap_or_else(|| panic!("{out:?} printed nothing"));
        serde_json::from_str(last).unwrap()
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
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

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn learner(fleet: &str, endpoint: &str, ckpt: &Path, out: &Path) -> Proc {
    Proc::spawn(
        Command::new(sibling_binary("learner"))
            .args(["--fleet", fleet, "--connect", endpoint, "--mode", "client"])
            .args(["--env", "snake", "--publish-interval-ms", "100"])
            .args(["--ack-interval-ms", "200"])
            .arg("--checkpoint")
            .arg(ckpt),
        out,
    )
}

#[tokio::test(flavor = "multi_thread")]
async fn learner_outage_loses_nothing_and_counts_nothing_twice() {
    let fleet = "outage";
    let dir = std::env::temp_dir().join(format!("bridge-outage-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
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
    let first = learner(fleet, &endpoint, &ckpt, &dir.join("learner1.out"));
    let worker = Proc::spawn(
        Command::new(sibling_binary("sim-worker"))
            .args(["--fleet", fleet, "--connect", &endpoint, "--mode", "client"])
            .args([
                "--env",
                "snake",
                "--envs",
                "1",
                "--rate",
                "30",
                "--duration",
                "3",
            ])
            .args(["--id", "w0"]),
        &dir.join("worker.out"),
    );
    worker.finish(&dir.join("worker.out"), Duration::from_secs(30));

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
    let bridge_out = dir.join("bridge.out");
    let bridge = Proc::spawn(
        Command::new(env!("CARGO_BIN_EXE_robot-bridge"))
            .args(["--fleet", fleet, "--connect", &endpoint, "--mode", "client"])
            .arg("--config")
            .arg(&cfg)
            .args(["--drain-ms", "10000"]),
        &bridge_out,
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
    let second = learner(fleet, &endpoint, &ckpt, &dir.join("learner2.out"));
    tokio::time::sleep(Duration::from_secs(6)).await;
    bridge.signal(libc::SIGTERM);
    let b = bridge.finish(&bridge_out, Duration::from_secs(30));
    second.signal(libc::SIGTERM);
    let l = second.finish(&dir.join("learner2.out"), Duration::from_secs(30));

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
