//! The suite's cluster: the roles it (re)starts as child processes of this executable
//! (`snakectl learner`, `sim-worker`, `robot-bridge`, `router`) and the processes running.

use agents::envs::{EnvArgs, EnvKind};
use keyexprs::runtime::{ChildProc, ZenohArgs};
use std::collections::{BTreeMap, HashMap};
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// The sim workers' ids.
pub(super) const WORKERS: [&str; 3] = ["w0", "w1", "w2"];
/// The robot bridge's id.
pub(super) const ROBOT: &str = "pi";
/// Every legitimate sender.
pub(super) const SENDERS: [&str; 4] = ["w0", "w1", "w2", ROBOT];
/// The senders behind the proxy.
pub(super) const CUT_OFF: [&str; 2] = [ROBOT, "w2"];
/// The suite's fleet.
pub(super) const FLEET: &str = "faults";

/// The suite's environment: the snake MDP of the built-in sim config, which the virtual
/// robot acts in.
pub(super) fn env() -> EnvArgs {
    EnvArgs {
        env: EnvKind::Snake,
        ..EnvArgs::default()
    }
}

/// Zenoh client options reaching `endpoint`, as command-line arguments.
fn client_args(endpoint: &str) -> Vec<String> {
    let mut z = ZenohArgs::connecting_to(FLEET, endpoint);
    z.mode = Some(keyexprs::runtime::Mode::Client);
    z.to_cli()
}

/// The suite's processes: how to (re)start each role.
pub(super) struct Cluster {
    exe: PathBuf,
    /// Where the logs, the checkpoint and the journal go.
    pub dir: PathBuf,
    /// The tap router's endpoint (the learner's).
    tap: String,
    /// The edge router's port (the senders').
    edge_port: u16,
    /// The proxy's endpoint (to the edge router).
    proxied: String,
    /// Processes started per role.
    runs: HashMap<String, u32>,
}

impl Cluster {
    /// The cluster of this executable's roles, with logs in `dir`: the learner on the tap
    /// router `tap`, the edge router on `edge_port`, the cut-off senders through `proxied`.
    pub fn new(dir: PathBuf, tap: String, edge_port: u16, proxied: String) -> anyhow::Result<Self> {
        Ok(Cluster {
            exe: std::env::current_exe()?,
            dir,
            tap,
            edge_port,
            proxied,
            runs: HashMap::new(),
        })
    }

    fn edge(&self) -> String {
        format!("tcp/127.0.0.1:{}", self.edge_port)
    }

    /// The learner's checkpoint file.
    pub fn checkpoint(&self) -> PathBuf {
        self.dir.join("learner.ckpt")
    }

    /// The robot bridge's journal directory.
    pub fn journal(&self) -> PathBuf {
        self.dir.join(format!("{ROBOT}-journal"))
    }

    /// Processes started of `role`.
    pub fn runs(&self, role: &str) -> u32 {
        self.runs.get(role).copied().unwrap_or(0)
    }

    /// Starts role `learner`, `router`, a worker id or [`ROBOT`]; logs go to
    /// `<dir>/<role>-<n>.{out,log}`.
    pub fn spawn(&mut self, role: &str) -> anyhow::Result<ChildProc> {
        self.spawn_as(role, role, &[])
    }

    /// Starts a learner without a checkpoint (`--ephemeral`, the same node id): its
    /// acknowledgements are not durable. Logs go to `<dir>/learner-ephemeral-<n>.*`.
    pub fn spawn_ephemeral_learner(&mut self) -> anyhow::Result<ChildProc> {
        self.spawn_as("learner-ephemeral", "learner-ephemeral", &[])
    }

    /// Starts the robot bridge on its journal with the bridge config file `config`.
    pub fn spawn_bridge_with(&mut self, config: &std::path::Path) -> anyhow::Result<ChildProc> {
        let config = config.display().to_string();
        self.spawn_as(ROBOT, ROBOT, &["--config", &config])
    }

    /// Runs `snakectl estop engage|release --robot pi --by suite` on the tap router: it
    /// re-sends until the robot's stats confirm the new state, or fails after its default
    /// 10 s (given 20 s to exit before it is killed).
    pub async fn estop(&mut self, engage: bool) -> anyhow::Result<()> {
        let action = if engage { "engage" } else { "release" };
        let mut cli = self.spawn_as(action, &format!("estop-{action}"), &[])?;
        let deadline = Instant::now() + Duration::from_secs(20);
        loop {
            if let Some(status) = cli.exited() {
                anyhow::ensure!(status.success(), "snakectl estop {action} failed: {status}");
                return Ok(());
            }
            if Instant::now() > deadline {
                cli.kill();
                anyhow::bail!("snakectl estop {action} did not finish within 20 s");
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    }

    /// Starts `role` with `extra` arguments, logging as `<label>-<n>`.
    fn spawn_as(&mut self, role: &str, label: &str, extra: &[&str]) -> anyhow::Result<ChildProc> {
        let n = {
            let n = self.runs.entry(label.to_owned()).or_default();
            *n += 1;
            *n
        };
        let s = |v: &[&str]| v.iter().map(|x| x.to_string()).collect::<Vec<_>>();
        let mut a = match role {
            "learner" | "learner-ephemeral" => {
                let mut a = s(&["learner"]);
                a.extend(client_args(&self.tap));
                a.extend(env().to_cli());
                let checkpoint = self.checkpoint().display().to_string();
                a.extend(s(&if role == "learner" {
                    vec!["--checkpoint", &checkpoint]
                } else {
                    vec!["--ephemeral"]
                }));
                a.extend(s(&[
                    "--publish-interval-ms",
                    "200",
                    "--ack-interval-ms",
                    "200",
                ]));
                a
            }
            "engage" | "release" => {
                let mut a = s(&["estop", role]);
                a.extend(client_args(&self.tap));
                a.extend(s(&[
                    "--robot",
                    ROBOT,
                    "--by",
                    "suite",
                    "--reason",
                    "fault suite",
                ]));
                a
            }
            "router" => s(&[
                "router",
                "--fleet",
                FLEET,
                "--listen",
                &self.edge(),
                "--connect",
                &self.tap,
            ]),
            ROBOT => {
                let mut a = s(&["robot-bridge"]);
                a.extend(client_args(&self.proxied));
                a.extend(s(&[
                    "--id",
                    ROBOT,
                    "--journal-dir",
                    &self.journal().display().to_string(),
                    "--drain-ms",
                    "10000",
                ]));
                a
            }
            id => {
                let ep = if CUT_OFF.contains(&id) {
                    self.proxied.clone()
                } else {
                    self.edge()
                };
                let mut a = s(&["sim-worker"]);
                a.extend(client_args(&ep));
                a.extend(env().to_cli());
                // Two snakes at 10 primitives/s each: three workers, the learner and the
                // robot keep up on two cores.
                a.extend(s(&[
                    "--id",
                    id,
                    "--seed",
                    &n.to_string(),
                    "--rate",
                    "10",
                    "--envs",
                    "2",
                    "--resend-after-ms",
                    "1000",
                    "--drain-ms",
                    "6000",
                ]));
                a
            }
        };
        a.extend(s(extra));
        ChildProc::spawn(&format!("{label}-{n}"), &self.exe, &a, &self.dir)
    }

    /// Starts the edge router and waits (bounded) until it accepts connections; a restart
    /// that loses the race for its port is retried.
    pub async fn start_router(&mut self, within: Duration) -> anyhow::Result<ChildProc> {
        let deadline = Instant::now() + within;
        let mut router = self.spawn("router")?;
        loop {
            if std::net::TcpStream::connect(("127.0.0.1", self.edge_port)).is_ok() {
                return Ok(router);
            }
            anyhow::ensure!(
                Instant::now() < deadline,
                "the edge router did not listen within {within:?}"
            );
            if router.exited().is_some() {
                router = self.spawn("router")?;
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    }
}

/// The processes running: the edge router, the learner and every sender.
pub(super) struct Nodes {
    pub edge: ChildProc,
    pub learner: ChildProc,
    pub senders: BTreeMap<&'static str, ChildProc>,
}

impl Nodes {
    /// Starts the edge router (bounded by `within`), the learner and every sender.
    pub async fn start(cluster: &mut Cluster, within: Duration) -> anyhow::Result<Nodes> {
        let edge = cluster.start_router(within).await?;
        let learner = cluster.spawn("learner")?;
        let mut senders = BTreeMap::new();
        for id in SENDERS {
            senders.insert(id, cluster.spawn(id)?);
        }
        Ok(Nodes {
            edge,
            learner,
            senders,
        })
    }

    /// Every sender stops and waits for its last acks (the robot for its whole journal),
    /// then the learner checkpoints, then the edge router stops. Returns whether the learner
    /// exited cleanly.
    pub async fn drain(&mut self) -> bool {
        for s in self.senders.values() {
            s.terminate();
        }
        for s in self.senders.values_mut() {
            s.wait_or_kill(Duration::from_secs(20));
        }
        tokio::time::sleep(Duration::from_millis(500)).await;
        let clean = self
            .learner
            .stop(Duration::from_secs(20))
            .is_some_and(|s| s.success());
        self.edge.stop(Duration::from_secs(5));
        clean
    }
}
