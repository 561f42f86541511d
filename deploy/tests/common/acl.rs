//! Shared pieces of the access-control tests (acl.rs over tcp, acl_tls.rs over mutual TLS):
//! throwaway passwords, the shipped configs instantiated with them, a real `snakectl router`
//! process, nodes started with a config file, and forged messages to try the list with.

use super::{snakectl, Cluster};
use agents::Transition;
use deploy::children::ChildProc;
use keyexprs::{encode, PackedTransitions, Policy, Source, TransitionBatch, SCHEMA_VERSION};
use rand::distr::{Alphanumeric, SampleString};
use std::borrow::Cow;
use std::path::Path;
use std::time::{Duration, Instant};

/// The usernames of the shipped list, one per role.
pub const USERS: [&str; 5] = ["learner", "sim", "robot", "operator", "watcher"];

/// Throwaway credentials: a random password per role.
pub struct Credentials(Vec<(&'static str, String)>);

impl Credentials {
    pub fn generate() -> Self {
        let mut rng = rand::rng();
        Credentials(
            USERS
                .iter()
                .map(|&u| (u, Alphanumeric.sample_string(&mut rng, 24)))
                .collect(),
        )
    }

    pub fn password(&self, user: &str) -> &str {
        &self.0.iter().find(|(u, _)| *u == user).unwrap().1
    }

    /// The router's `user:password` dictionary.
    pub fn dictionary(&self) -> String {
        self.0.iter().map(|(u, p)| format!("{u}:{p}\n")).collect()
    }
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

/// A real `snakectl router --zenoh-config <config> --listen <endpoint>`, once its port
/// accepts connections (bounded wait).
pub fn start_router(config: &Path, endpoint: &str, port: u16, dir: &Path) -> ChildProc {
    let router = ChildProc::spawn(
        "router",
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
    ChildProc::spawn(name, snakectl(), &a, &c.dir).unwrap()
}

/// A well-formed policy of `fleet` with version `version`, from nobody entitled to send it.
pub fn forged_policy(fleet: &str, version: u64) -> Vec<u8> {
    let spec = sim::worker::EnvArgs::default().spec().unwrap();
    let n = spec.ram.spec().n_states;
    encode(&Policy {
        schema_version: SCHEMA_VERSION,
        fleet: fleet.into(),
        env_hash: keyexprs::env_hash(&spec),
        version,
        agent: "forged".into(),
        actions: vec![0; n],
        values: vec![0.0; n],
        knownness: vec![1.0; n],
        types: vec![0; n],
        n_types: 1,
        sim_transitions: 0,
        real_transitions: 0,
    })
    .unwrap()
}

/// The number of transitions in a [`forged_batch`].
pub const FORGED_TRANSITIONS: usize = 50;

/// A well-formed batch of [`FORGED_TRANSITIONS`] transitions from `worker`.
pub fn forged_batch(fleet: &str, source: Source, worker: &str) -> Vec<u8> {
    let spec = sim::worker::EnvArgs::default().spec().unwrap();
    let ts = vec![
        Transition {
            state: 0,
            action: 0,
            outcome: 0,
            reward: 0.0,
        };
        FORGED_TRANSITIONS
    ];
    encode(&TransitionBatch {
        schema_version: SCHEMA_VERSION,
        fleet: Cow::Borrowed(fleet),
        env_hash: keyexprs::env_hash(&spec),
        source,
        worker_id: Cow::Borrowed(worker),
        run_id: 1,
        seq: 0,
        low_water: 0,
        policy_version: 0,
        transitions: PackedTransitions::from_transitions(&ts),
    })
    .unwrap()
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
pub async fn wait_worker_version(c: &Cluster, name: &str, version: u64, limit: Duration) {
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
