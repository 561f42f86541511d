//! Shared pieces of the access-control tests (acl.rs over tcp, acl_tls.rs over mutual TLS):
//! the test roster, throwaway passwords, the router config `snakectl acl` writes for it and
//! the shipped client configs instantiated with them, a real `snakectl router` process,
//! nodes started with a config file, and forged messages to try the list with.

use super::{snakectl, Cluster};
use agents::model::Transition;
use keyexprs::runtime::{free_port, ChildProc};
use keyexprs::{
    encode, BatchStamp, FleetKeys, PackedTransitions, Policy, Role, Source, TransitionBatch,
};
use rand::distr::{Alphanumeric, SampleString};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// The test roster (`ROLE:ID`; the id is the username): the learner process, sim worker
/// process `w0`, sim worker `control` (in-test sessions), robot `pi`, motion capture
/// `mocap`, an operator and a watcher.
pub const NODES: [&str; 7] = [
    "learner:learner",
    "sim:w0",
    "sim:control",
    "robot:pi",
    "pose:mocap",
    "operator:operator",
    "watcher:watcher",
];

/// Throwaway credentials: a random password per node.
pub struct Credentials(Vec<(&'static str, String)>);

impl Credentials {
    /// A password for each node of [`NODES`].
    pub fn generate() -> Self {
        let users: Vec<&'static str> = NODES.iter().map(|n| n.split_once(':').unwrap().1).collect();
        Credentials::for_users(&users)
    }

    /// A password for each of `users`.
    pub fn for_users(users: &[&'static str]) -> Self {
        let mut rng = rand::rng();
        Credentials(
            users
                .iter()
                .map(|u| (*u, Alphanumeric.sample_string(&mut rng, 24)))
                .collect(),
        )
    }

    pub fn password(&self, user: &str) -> &str {
        &self.0.iter().find(|(u, _)| *u == user).unwrap().1
    }

    /// Writes a router's `user:password` dictionary of `users` to `path`.
    pub fn write_dictionary(&self, path: &Path, users: &[&str]) {
        let text: String = users
            .iter()
            .map(|u| format!("{u}:{}\n", self.password(u)))
            .collect();
        std::fs::write(path, text).unwrap();
    }
}

/// A lab of throwaway credentials around a router to start: a random password per node, a
/// free loopback port, the router's endpoint on it and a fresh directory for the files.
pub struct Lab {
    pub creds: Credentials,
    pub port: u16,
    pub endpoint: String,
    pub dir: PathBuf,
    scheme: &'static str,
}

impl Lab {
    /// A lab whose router will listen on `<scheme>/127.0.0.1:<port>`, files in
    /// [`fresh_dir`]`(name)`.
    pub fn new(scheme: &'static str, name: &str) -> Lab {
        let port = free_port().unwrap();
        Lab {
            creds: Credentials::generate(),
            port,
            endpoint: format!("{scheme}/127.0.0.1:{port}"),
            dir: fresh_dir(name),
            scheme,
        }
    }

    /// The router config of [`NODES`] in `fleet`, written by a real `snakectl acl` (its
    /// `USERS_FILE` the lab's dictionary, and `subs` replaced), as a real `snakectl router`
    /// process on the lab's endpoint ([`start_router`]).
    pub fn start_router(&self, fleet: &str, subs: &[(&str, &str)]) -> ChildProc {
        let config = self.dir.join("router.json5");
        let users = self.dir.join("users.txt");
        let all: Vec<&str> = self.creds.0.iter().map(|(u, _)| *u).collect();
        self.creds.write_dictionary(&users, &all);
        let users = users.display().to_string();
        let subs: Vec<(&str, &str)> = [("USERS_FILE", users.as_str())]
            .into_iter()
            .chain(subs.iter().copied())
            .collect();
        let acl = [
            "--fleet",
            fleet,
            "--link",
            self.scheme,
            "--listen",
            &self.endpoint,
        ];
        write_router_config(&self.dir, &config, &acl, &NODES, &subs);
        start_router("router", &config, &self.endpoint, self.port, &self.dir)
    }
}

/// Writes `out` with a real `snakectl acl <args> --node <n>... --out <out>`, then replaces
/// each `(from, to)` of `subs` in it (each must be there).
pub fn write_router_config(
    dir: &Path,
    out: &Path,
    args: &[&str],
    nodes: &[&str],
    subs: &[(&str, &str)],
) {
    let mut a: Vec<String> = ["acl"].iter().chain(args).map(|s| s.to_string()).collect();
    a.extend(["--out".into(), out.display().to_string()]);
    a.extend(
        nodes
            .iter()
            .flat_map(|n| ["--node".to_owned(), n.to_string()]),
    );
    let mut acl = ChildProc::spawn("acl", snakectl(), &a, dir).unwrap();
    let status = acl.wait_or_kill(Duration::from_secs(20));
    assert!(status.is_some_and(|s| s.success()), "snakectl acl failed");
    let mut text = std::fs::read_to_string(out).unwrap();
    for (from, to) in subs {
        assert!(text.contains(from), "the router config lacks {from}");
        text = text.replace(from, to);
    }
    std::fs::write(out, text).unwrap();
}

/// A fresh, empty `<temp>/<name>-<pid>` directory.
pub fn fresh_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// The shipped `template` (relative to deploy/) with each `(from, to)` replaced, written to
/// `out`; fails if the template lacks a placeholder.
pub fn instantiate(template: &str, subs: &[(&str, &str)], out: &Path) {
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join(template);
    let mut text = std::fs::read_to_string(shipped).unwrap();
    for (from, to) in subs {
        assert!(text.contains(from), "{template} lacks {from}");
        text = text.replace(from, to);
    }
    std::fs::write(out, text).unwrap();
}

/// A real `snakectl router --zenoh-config <config> --listen <endpoint>` named `name`, once
/// its port accepts connections (bounded wait).
pub fn start_router(name: &str, config: &Path, endpoint: &str, port: u16, dir: &Path) -> ChildProc {
    let router = ChildProc::spawn(
        name,
        snakectl(),
        &[
            "router".into(),
            "--zenoh-config".into(),
            config.display().to_string(),
            "--listen".into(),
            endpoint.into(),
        ],
        dir,
    )
    .unwrap();
    let deadline = Instant::now() + Duration::from_secs(10);
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(Instant::now() < deadline, "the router never listened");
        std::thread::sleep(Duration::from_millis(50));
    }
    router
}

/// `snakectl <cmd> --zenoh-config <config> --fleet F <extra...>`: a node whose only way in
/// is its config file.
pub fn spawn_node(c: &Cluster, name: &str, config: &Path, cmd: &str, extra: &[&str]) -> ChildProc {
    let config = config.display().to_string();
    let mut a: Vec<String> = [cmd, "--zenoh-config", &config, "--fleet", &c.fleet]
        .iter()
        .map(|s| s.to_string())
        .collect();
    a.extend(extra.iter().map(|s| s.to_string()));
    let state = c.state_home();
    let env = [("XDG_STATE_HOME", state.as_str())];
    ChildProc::spawn_with_env(name, snakectl(), &a, &env, &c.dir).unwrap()
}

/// A well-formed policy of `fleet` with version `version`, from nobody entitled to send it.
pub fn forged_policy(fleet: &str, version: u64) -> Vec<u8> {
    let spec = agents::envs::EnvArgs::default().spec().unwrap();
    let p = Policy::constant(
        fleet,
        spec.fingerprint(),
        version,
        spec.ram.spec().n_states,
        0,
    );
    encode(&Policy {
        agent: "forged".into(),
        knownness: vec![1.0; p.n_states()],
        ..p
    })
    .unwrap()
}

/// A learner and a sim worker `w0` through their own client configs; returns once the
/// learner published a policy (version 2 or later, resting on sim transitions) and `w0` is alive.
pub async fn start_learner_and_worker(
    c: &Cluster,
    learner_cfg: &Path,
    sim_cfg: &Path,
) -> (ChildProc, ChildProc) {
    let learner = spawn_node(
        c,
        "learner",
        learner_cfg,
        "learner",
        &["--publish-interval-ms", "100", "--ack-interval-ms", "200"],
    );
    let w0 = spawn_node(
        c,
        "w0",
        sim_cfg,
        "sim-worker",
        &["--id", "w0", "--rate", "500", "--envs", "2"],
    );
    let first = c
        .wait_policy(Duration::from_secs(30), |p| p.version >= 2)
        .await;
    assert!(first.sim_transitions > 0);
    c.wait_alive(Role::Sim, "w0", Duration::from_secs(10)).await;
    (learner, w0)
}

/// Stops `w0` and the learner and checks the learner's summary: `w0`'s and the `control`
/// sender's transitions were folded, none of `intruders`', `real` real ones, nothing
/// malformed. Returns the summary.
pub fn stop_and_check_the_learner(
    c: &Cluster,
    learner: &mut ChildProc,
    w0: &mut ChildProc,
    intruders: &[&str],
    real: u64,
) -> serde_json::Value {
    let _ = c.summary(w0);
    let l = c.summary(learner);
    let per = l["per_worker"].as_object().unwrap();
    assert!(per["w0"].as_u64().unwrap() > 0);
    assert_eq!(per["control"].as_u64(), Some(FORGED_TRANSITIONS as u64));
    for intruder in intruders {
        assert!(
            !per.contains_key(*intruder),
            "{intruder}'s transitions reached the learner"
        );
    }
    assert_eq!(l["real_transitions"], real);
    assert_eq!(l["rejected"]["malformed"], 0);
    l
}

/// The number of transitions in a [`forged_batch`].
pub const FORGED_TRANSITIONS: usize = 50;

/// A well-formed batch of [`FORGED_TRANSITIONS`] transitions from `worker`.
pub fn forged_batch(fleet: &str, source: Source, worker: &str) -> Vec<u8> {
    encode(&forged(fleet, source, worker)).unwrap()
}

/// The [`TransitionBatch`] of [`forged_batch`], to be altered before it is encoded.
pub fn forged(fleet: &str, source: Source, worker: &str) -> TransitionBatch<'static> {
    let spec = agents::envs::EnvArgs::default().spec().unwrap();
    let ts = vec![Transition::default(); FORGED_TRANSITIONS];
    BatchStamp {
        fleet: fleet.into(),
        env_hash: spec.fingerprint(),
        source,
        worker_id: worker.into(),
        run_id: 1,
    }
    .batch(0, 0, 0, PackedTransitions::from_transitions(&ts))
    .into_owned()
}

/// Puts a [`forged_batch`] from `worker` on its transition key of fleet `fleet`.
pub async fn put_forged_batch(session: &zenoh::Session, fleet: &str, source: Source, worker: &str) {
    let keys = FleetKeys::new(fleet).unwrap();
    session
        .put(
            keys.transitions(source, worker).unwrap(),
            forged_batch(fleet, source, worker),
        )
        .await
        .unwrap();
}

/// The version of the policy [`put_controls`] puts.
pub const ALLOWED_VERSION: u64 = 2_000_000_000;

/// The controls: a [`forged_batch`] from `control` through `sim` and a policy of version
/// [`ALLOWED_VERSION`] through `learner` (sessions of the roles that may put them); returns
/// once worker `w0` switched to that policy.
pub async fn put_controls(c: &Cluster, sim: &zenoh::Session, learner: &zenoh::Session) {
    put_forged_batch(sim, &c.fleet, Source::Sim, "control").await;
    learner
        .put(c.keys.policy(), forged_policy(&c.fleet, ALLOWED_VERSION))
        .await
        .unwrap();
    wait_worker_version(c, "w0", ALLOWED_VERSION, Duration::from_secs(10)).await;
}

/// The policy versions a worker reported switching to.
pub fn worker_versions(c: &Cluster, name: &str) -> Vec<u64> {
    std::fs::read_to_string(c.dir.join(format!("{name}.out")))
        .unwrap_or_default()
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .filter(|v| v["event"] == "policy")
        .filter_map(|v| v["version"].as_u64())
        .collect()
}

/// Waits (bounded) until worker `name` reports switching to policy `version`.
async fn wait_worker_version(c: &Cluster, name: &str, version: u64, limit: Duration) {
    let deadline = Instant::now() + limit;
    while !worker_versions(c, name).contains(&version) {
        assert!(
            Instant::now() < deadline,
            "policy {version} never reached {name}: the test proves nothing"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// Receives on `sub` for `wait`; returns how many samples arrived.
pub async fn count_received(
    sub: &zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
    wait: Duration,
) -> usize {
    let mut n = 0;
    let deadline = Instant::now() + wait;
    while let Ok(Ok(_)) = tokio::time::timeout(
        deadline.saturating_duration_since(Instant::now()),
        sub.recv_async(),
    )
    .await
    {
        n += 1;
    }
    n
}
