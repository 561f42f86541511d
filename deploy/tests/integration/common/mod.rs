//! Shared harness of the operations tests: a router session on a free loopback port, real
//! `snakectl` child processes (killed on drop), bounded waits.

pub mod acl;
pub mod robot;
pub mod tls;

use keyexprs::runtime::{free_port, newest_policy, ChildProc, ZenohArgs};
use keyexprs::{FleetKeys, Policy, Role};
use std::path::{Path, PathBuf};
use std::process::ExitStatus;
use std::time::{Duration, Instant};

/// A policy of `fleet` for the default snake MDP (the robot bridge's) that always takes
/// the fastest primitive.
pub fn snake_policy(fleet: &str, version: u64) -> Policy {
    let spec = sim::config::SimConfig::default().task().spec();
    Policy::constant(
        fleet,
        spec.fingerprint(),
        version,
        spec.ram.spec().n_states,
        7,
    )
}

/// The snakectl binary under test.
pub fn snakectl() -> &'static Path {
    Path::new(env!("CARGO_BIN_EXE_snakectl"))
}

/// A router session and a temp dir for the children's output.
pub struct Cluster {
    pub endpoint: String,
    pub fleet: String,
    pub keys: FleetKeys,
    pub session: zenoh::Session,
    pub dir: PathBuf,
}

/// The children's output stays behind only when the test failed.
impl Drop for Cluster {
    fn drop(&mut self) {
        if !std::thread::panicking() {
            let _ = std::fs::remove_dir_all(&self.dir);
        }
    }
}

impl Cluster {
    /// A router in the test process on a free port.
    pub async fn new(fleet: &str) -> Cluster {
        let endpoint = format!("tcp/127.0.0.1:{}", free_port().unwrap());
        let args = ZenohArgs::router_on(fleet, &endpoint);
        let session = args.open().await.unwrap();
        Cluster::around(fleet, endpoint, session)
    }

    /// A harness around an existing session that reaches `endpoint`.
    pub fn around(fleet: &str, endpoint: String, session: zenoh::Session) -> Cluster {
        let dir = std::env::temp_dir().join(format!("ops-{fleet}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        Cluster {
            endpoint,
            fleet: fleet.into(),
            keys: FleetKeys::new(fleet).unwrap(),
            session,
            dir,
        }
    }

    /// `snakectl <cmd...> --fleet F --connect E --mode client <extra...>`.
    pub fn spawn(&self, name: &str, cmd: &[&str], extra: &[&str]) -> ChildProc {
        let mut args: Vec<String> = cmd.iter().map(|s| s.to_string()).collect();
        args.extend(ZenohArgs::client_of(&self.fleet, &self.endpoint).to_cli());
        args.extend(extra.iter().map(|s| s.to_string()));
        let state = self.state_home();
        let env = [("XDG_STATE_HOME", state.as_str())];
        ChildProc::spawn_with_env(name, snakectl(), &args, &env, &self.dir).unwrap()
    }

    /// The children's `XDG_STATE_HOME`: learners keep their default state in this
    /// cluster's directory, removed with it.
    pub fn state_home(&self) -> String {
        self.dir.join("state").display().to_string()
    }

    /// A learner with fast cadences.
    pub fn learner(&self, name: &str, extra: &[&str]) -> ChildProc {
        let mut a = vec![
            "--id",
            name,
            "--publish-interval-ms",
            "100",
            "--ack-interval-ms",
            "200",
            "--stats-interval-ms",
            "200",
        ];
        a.extend_from_slice(extra);
        self.spawn(name, &["learner"], &a)
    }

    /// A sim worker on the grid.
    pub fn worker(&self, id: &str, seed: u64, rate: &str, extra: &[&str]) -> ChildProc {
        let seed = seed.to_string();
        let mut a = vec![
            "--id",
            id,
            "--seed",
            &seed,
            "--rate",
            rate,
            "--envs",
            "4",
            "--stats-interval-ms",
            "200",
            "--resend-after-ms",
            "1000",
        ];
        a.extend_from_slice(extra);
        self.spawn(id, &["sim-worker"], &a)
    }

    /// A learner (with `learner_extra`), once alive, and sim workers `w0` and `w1` stepping
    /// at `rate`; returns them once a policy rests on more than `transitions` sim transitions.
    pub async fn learning(
        &self,
        learner_extra: &[&str],
        rate: &str,
        transitions: u64,
    ) -> (ChildProc, ChildProc, ChildProc) {
        let learner = self.learner("learner", learner_extra);
        self.wait_alive(Role::Learner, "learner", Duration::from_secs(10))
            .await;
        let w0 = self.worker("w0", 0, rate, &[]);
        let w1 = self.worker("w1", 1, rate, &[]);
        self.wait_policy(Duration::from_secs(30), |p| p.sim_transitions > transitions)
            .await;
        (learner, w0, w1)
    }

    /// Waits (bounded) until `alive/<role>/<id>` is visible.
    pub async fn wait_alive(&self, role: Role, id: &str, limit: Duration) {
        let key = self.keys.alive(role, id).unwrap();
        let deadline = Instant::now() + limit;
        loop {
            let replies = self
                .session
                .liveliness()
                .get(&key)
                .timeout(Duration::from_millis(300))
                .await
                .unwrap();
            while let Ok(r) = replies.recv_async().await {
                if r.result().is_ok() {
                    return;
                }
            }
            assert!(Instant::now() < deadline, "{key} never appeared");
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    }

    /// The newest policy answering `policy/latest` (within 500 ms).
    pub async fn latest_policy(&self) -> Option<Policy> {
        newest_policy(&self.session, &self.keys, Duration::from_millis(500))
            .await
            .ok()
            .flatten()
    }

    /// Polls the latest policy until `ok` holds, for at most `limit`.
    pub async fn wait_policy(&self, limit: Duration, ok: impl Fn(&Policy) -> bool) -> Policy {
        let deadline = Instant::now() + limit;
        loop {
            if let Some(p) = self.latest_policy().await.filter(|p| ok(p)) {
                return p;
            }
            assert!(Instant::now() < deadline, "timed out waiting for a policy");
            tokio::time::sleep(Duration::from_millis(200)).await;
        }
    }

    /// SIGTERMs `child`, waits (bounded) for a clean exit and returns its summary line.
    pub fn summary(&self, child: &mut ChildProc) -> serde_json::Value {
        let status = child.stop(Duration::from_secs(15));
        self.assert_clean(child, status);
        self.summary_of(child)
    }

    /// Waits (bounded) for `child` to exit successfully and returns its summary line.
    pub fn finished(&self, child: &mut ChildProc, limit: Duration) -> serde_json::Value {
        self.finished_plain(child, limit);
        self.summary_of(child)
    }

    /// Waits (bounded) for `child` to exit successfully (no summary line expected).
    pub fn finished_plain(&self, child: &mut ChildProc, limit: Duration) {
        let status = child.wait_or_kill(limit);
        self.assert_clean(child, status);
    }

    /// Fails (with its stderr) unless `child` exited successfully.
    fn assert_clean(&self, child: &ChildProc, status: Option<ExitStatus>) {
        let log = std::fs::read_to_string(self.dir.join(format!("{}.log", child.name)))
            .unwrap_or_default();
        assert!(
            status.is_some_and(|s| s.success()),
            "{} did not exit cleanly ({status:?}): {log}",
            child.name
        );
    }

    /// The last `"event":"summary"` line `child` printed.
    fn summary_of(&self, child: &ChildProc) -> serde_json::Value {
        child
            .last_json_line(|v| v["event"] == "summary")
            .unwrap_or_else(|| panic!("no summary from {}", child.name))
    }

    /// The path of `name` in the test dir, as a string.
    pub fn path(&self, name: &str) -> String {
        self.dir.join(name).display().to_string()
    }
}

/// A bounded run of `snakectl faults ARGS --dir DIR/nodes --json DIR/report.json` (with the
/// environment `env`), given `limit` to finish: its exit status, its output and its report.
pub fn fault_suite(
    dir: &Path,
    args: &[&str],
    env: &[(&str, &str)],
    limit: Duration,
) -> (Option<ExitStatus>, String, serde_json::Value) {
    std::fs::create_dir_all(dir).unwrap();
    let report = dir.join("report.json");
    let args: Vec<String> = ["faults"]
        .iter()
        .chain(args)
        .map(|s| s.to_string())
        .chain([
            "--dir".into(),
            dir.join("nodes").display().to_string(),
            "--json".into(),
            report.display().to_string(),
        ])
        .collect();
    let mut suite = ChildProc::spawn_with_env("suite", snakectl(), &args, env, dir).unwrap();
    let status = suite.wait_or_kill(limit);
    let out = std::fs::read_to_string(dir.join("suite.out")).unwrap_or_default();
    let r = serde_json::from_slice(&std::fs::read(&report).unwrap_or_default())
        .unwrap_or_else(|e| panic!("no report ({e}): {out}"));
    (status, out, r)
}
