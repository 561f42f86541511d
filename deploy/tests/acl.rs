//! The shipped access-control config (deploy/acl/router.json5) with throwaway credentials made
//! at run time: a real `snakectl router` process, a real learner and sim worker, and sessions
//! of every role in the test. What a role may not put never arrives; the same payloads from
//! a role that may put them do.

mod common;

use agents::Transition;
use common::{snakectl, Cluster};
use deploy::children::{free_port, ChildProc};
use keyexprs::{
    encode, robot::EStop, FleetKeys, Mode, PackedTransitions, Policy, Role, Source,
    TransitionBatch, ZenohArgs, SCHEMA_VERSION,
};
use rand::distr::{Alphanumeric, SampleString};
use std::borrow::Cow;
use std::path::Path;
use std::time::{Duration, Instant};

const FLEET: &str = "acl";
const USERS: [&str; 5] = ["learner", "sim", "robot", "operator", "watcher"];

/// Throwaway credentials: a random password per role.
struct Credentials(Vec<(&'static str, String)>);

impl Credentials {
    fn generate() -> Self {
        let mut rng = rand::rng();
        Credentials(
            USERS
                .iter()
                .map(|&u| (u, Alphanumeric.sample_string(&mut rng, 24)))
                .collect(),
        )
    }

    fn password(&self, user: &str) -> &str {
        &self.0.iter().find(|(u, _)| *u == user).unwrap().1
    }

    /// The router's `user:password` dictionary.
    fn dictionary(&self) -> String {
        self.0.iter().map(|(u, p)| format!("{u}:{p}\n")).collect()
    }
}

/// `template` with each `(from, to)` replaced, written to `out`.
fn instantiate(template: &str, subs: &[(&str, &str)], out: &Path) {
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join(template);
    let mut text = std::fs::read_to_string(shipped).unwrap();
    for (from, to) in subs {
        assert!(text.contains(from), "{template} lacks {from}");
        text = text.replace(from, to);
    }
    std::fs::write(out, text).unwrap();
}

async fn session_as(endpoint: &str, user: &str, password: &str) -> zenoh::Result<zenoh::Session> {
    let args = ZenohArgs {
        fleet: FLEET.into(),
        connect: vec![endpoint.into()],
        mode: Some(Mode::Client),
        ..ZenohArgs::default()
    };
    let mut c = args.config()?;
    c.insert_json5("transport/auth/usrpwd/user", &format!("{user:?}"))?;
    c.insert_json5("transport/auth/usrpwd/password", &format!("{password:?}"))?;
    zenoh::open(c).await
}

fn forged_policy(version: u64) -> Vec<u8> {
    let spec = sim::worker::EnvArgs::default().spec().unwrap();
    let n = spec.ram.spec().n_states;
    encode(&Policy {
        schema_version: SCHEMA_VERSION,
        fleet: FLEET.into(),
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

const FORGED_TRANSITIONS: usize = 50;

fn forged_batch(source: Source, worker: &str) -> Vec<u8> {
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
        fleet: Cow::Borrowed(FLEET),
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
fn worker_versions(c: &Cluster, name: &str) -> Vec<u64> {
    std::fs::read_to_string(c.dir.join(format!("{name}.out")))
        .unwrap_or_default()
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .filter(|v| v["event"] == "policy")
        .filter_map(|v| v["version"].as_u64())
        .collect()
}

/// Receives on `key` for `wait`; returns how many samples arrived.
async fn count_received(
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

#[tokio::test(flavor = "multi_thread")]
async fn the_acl_keeps_unauthorised_puts_from_workers_and_the_learner() {
    let creds = Credentials::generate();
    let port = free_port().unwrap();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let dir = std::env::temp_dir().join(format!("acl-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let users = dir.join("users.txt");
    std::fs::write(&users, creds.dictionary()).unwrap();
    let router_cfg = dir.join("router.json5");
    instantiate(
        "acl/router.json5",
        &[("USERS_FILE", &users.display().to_string())],
        &router_cfg,
    );
    for role in ["learner", "sim"] {
        instantiate(
            "acl/client.json5",
            &[
                ("ROUTER_HOST:7447", &format!("127.0.0.1:{port}")),
                ("\"USER\"", &format!("{role:?}")),
                ("PASSWORD", creds.password(role)),
            ],
            &dir.join(format!("{role}.json5")),
        );
    }
    let _router = ChildProc::spawn(
        "router",
        snakectl(),
        &[
            "router".into(),
            "--zenoh-config".into(),
            router_cfg.display().to_string(),
            "--listen".into(),
            endpoint.clone(),
        ],
        &dir,
    )
    .unwrap();
    let deadline = Instant::now() + Duration::from_secs(10);
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(Instant::now() < deadline, "the router never listened");
        std::thread::sleep(Duration::from_millis(50));
    }

    let watcher = session_as(&endpoint, "watcher", creds.password("watcher"))
        .await
        .unwrap();
    let c = Cluster::around(FLEET, endpoint.clone(), watcher);
    let cfg = |role: &str| dir.join(format!("{role}.json5")).display().to_string();
    let spawn = |name: &str, role: &str, cmd: &str, extra: &[&str]| {
        let mut a: Vec<String> = [cmd, "--zenoh-config", &cfg(role), "--fleet", FLEET]
            .iter()
            .map(|s| s.to_string())
            .collect();
        a.extend(extra.iter().map(|s| s.to_string()));
        ChildProc::spawn(name, snakectl(), &a, &c.dir).unwrap()
    };
    let mut learner = spawn(
        "learner",
        "learner",
        "learner",
        &["--publish-interval-ms", "100", "--ack-interval-ms", "200"],
    );
    let mut w0 = spawn(
        "w0",
        "sim",
        "sim-worker",
        &["--id", "w0", "--rate", "500", "--envs", "2"],
    );
    // The watcher may read: it sees the learner's policies through policy/latest.
    let first = c
        .wait_policy(Duration::from_secs(30), |p| p.version >= 2)
        .await;
    assert!(first.sim_transitions > 0);
    c.wait_alive(Role::Sim, "w0", Duration::from_secs(10)).await;

    // Wrong or missing credentials: no session at all.
    for (user, pw) in [("sim", "not-the-password"), ("nobody", "x")] {
        let opened =
            tokio::time::timeout(Duration::from_secs(10), session_as(&endpoint, user, pw)).await;
        assert!(
            !matches!(opened, Ok(Ok(_))),
            "{user} opened a session with a wrong password"
        );
    }

    let keys = FleetKeys::new(FLEET).unwrap();
    let sim = session_as(&endpoint, "sim", creds.password("sim"))
        .await
        .unwrap();
    let forbidden = 1_000_000_000;
    // A watcher and a sim worker try to publish a policy; a watcher tries sim transitions;
    // a sim worker tries real ones.
    c.session
        .put(keys.policy(), forged_policy(forbidden))
        .await
        .unwrap();
    sim.put(keys.policy(), forged_policy(forbidden + 1))
        .await
        .unwrap();
    c.session
        .put(
            keys.transitions(Source::Sim, "intruder").unwrap(),
            forged_batch(Source::Sim, "intruder"),
        )
        .await
        .unwrap();
    sim.put(
        keys.transitions(Source::Real, "intruder2").unwrap(),
        forged_batch(Source::Real, "intruder2"),
    )
    .await
    .unwrap();

    // The e-stop reaches a robot only, and only from an operator.
    let robot = session_as(&endpoint, "robot", creds.password("robot"))
        .await
        .unwrap();
    let operator = session_as(&endpoint, "operator", creds.password("operator"))
        .await
        .unwrap();
    let robot_sub = robot.declare_subscriber(keys.estop()).await.unwrap();
    // Another session: a session's own puts reach its own subscribers without the router.
    let watcher2 = session_as(&endpoint, "watcher", creds.password("watcher"))
        .await
        .unwrap();
    let watcher_sub = watcher2.declare_subscriber(keys.estop()).await.unwrap();
    tokio::time::sleep(Duration::from_millis(500)).await;
    let estop = serde_json::to_vec(&EStop {
        schema_version: SCHEMA_VERSION,
        engage: true,
        reason: "acl test".into(),
    })
    .unwrap();
    sim.put(keys.estop(), estop.clone()).await.unwrap();
    c.session.put(keys.estop(), estop.clone()).await.unwrap();
    assert_eq!(
        count_received(&robot_sub, Duration::from_millis(1000)).await,
        0,
        "an e-stop from a non-operator reached the robot"
    );
    operator.put(keys.estop(), estop).await.unwrap();
    assert_eq!(
        count_received(&robot_sub, Duration::from_millis(1000)).await,
        1
    );
    assert_eq!(
        count_received(&watcher_sub, Duration::ZERO).await,
        0,
        "a watcher read the e-stop"
    );

    // Controls: the same payloads from the roles that may put them do arrive.
    sim.put(
        keys.transitions(Source::Sim, "control").unwrap(),
        forged_batch(Source::Sim, "control"),
    )
    .await
    .unwrap();
    let learner_user = session_as(&endpoint, "learner", creds.password("learner"))
        .await
        .unwrap();
    let allowed = 2_000_000_000;
    learner_user
        .put(keys.policy(), forged_policy(allowed))
        .await
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(10);
    while !worker_versions(&c, "w0").contains(&allowed) {
        assert!(
            Instant::now() < deadline,
            "the learner user's policy never reached the worker: the test proves nothing"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let versions = worker_versions(&c, "w0");
    assert!(
        !versions.contains(&forbidden) && !versions.contains(&(forbidden + 1)),
        "an unauthorised policy reached the worker: {versions:?}"
    );

    let _ = c.summary(&mut w0);
    let l = c.summary(&mut learner);
    let per = l["per_worker"].as_object().unwrap();
    assert!(per["w0"].as_u64().unwrap() > 0);
    assert_eq!(per["control"].as_u64(), Some(FORGED_TRANSITIONS as u64));
    for intruder in ["intruder", "intruder2"] {
        assert!(
            !per.contains_key(intruder),
            "{intruder}'s transitions reached the learner"
        );
    }
    assert_eq!(l["real_transitions"], 0);
    assert_eq!(l["rejected"]["malformed"], 0);
    let _ = std::fs::remove_dir_all(&dir);
}
