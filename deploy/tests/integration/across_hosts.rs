//! A fleet across hosts: six network namespaces on this machine ([`deploy::lab`]), with
//! addresses from 198.18.0.0/15 that exist only inside them, running the real binaries: a
//! router host, a learner host, two sim sites with two workers each, a robot host with the
//! bridge on the virtual robot, and a watcher host. Both sim sites reach the router through
//! a relay with 20 ± 5 ms of one-way delay; the robot's link has the same delay, stalls for
//! 1 s in every 6 s and is rate-limited to 1 Mbit/s with `tbf`; the watcher watches through
//! the sites' relay. The router is the access-controlled one of deploy/README.md: mutual TLS
//! plus a password per node, with the list `snakectl acl` writes for the roster below, and
//! every node reaches it through its own copy of the shipped `client-tls.json5` (throwaway
//! certificates and passwords, made at run time).
//!
//! What must hold there:
//! - every node is started before the router, and all of them connect once it is up;
//! - the links are shaped: no policy reaches the watcher sooner than the shortest delay;
//! - site B is cut off for 10 s (its link down) and rejoins: a newer policy reaches both of
//!   its workers;
//! - exactly once: at the end, the learner's count of each sender's transitions equals what
//!   that sender had acknowledged, with nothing left unacknowledged, for sim and for real.
//!
//! Needs root (namespaces): without them the test fails and says why; it never falls back to
//! loopback.

use crate::common;

use common::acl::{write_router_config, Credentials};
use common::tls::{client_config, Authority};
use deploy::lab::{Host, Lab};
use keyexprs::runtime::ChildProc;
use rcgen::ExtendedKeyUsagePurpose;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

const ROUTER_PORT: u16 = 7447;
const SITE_RELAY_PORT: u16 = 7448;
const ROBOT_RELAY_PORT: u16 = 7449;
const FLEET: &str = "lab";
const SITE_A: [&str; 2] = ["hosta-w0", "hosta-w1"];
const SITE_B: [&str; 2] = ["hostb-w0", "hostb-w1"];
/// The roster of deploy/README.md's "Three sites under systemd".
const NODES: [&str; 7] = [
    "learner:learner",
    "sim:hosta-w0",
    "sim:hosta-w1",
    "sim:hostb-w0",
    "sim:hostb-w1",
    "robot:pi",
    "watcher:laptop",
];

fn snakectl() -> &'static Path {
    Path::new(env!("CARGO_BIN_EXE_snakectl"))
}

fn strings(args: &[&str]) -> Vec<String> {
    args.iter().map(|s| s.to_string()).collect()
}

/// A node of the fleet whose only way in is its client config `config`.
fn client(config: &Path) -> Vec<String> {
    strings(&[
        "--fleet",
        FLEET,
        "--zenoh-config",
        &config.display().to_string(),
    ])
}

/// `snakectl <args>` in `host`.
fn run(host: &Host, name: &str, args: Vec<String>, dir: &Path) -> ChildProc {
    host.spawn(name, snakectl(), &args, dir).unwrap()
}

/// The JSON lines of `name`'s stdout.
fn lines(dir: &Path, name: &str) -> Vec<serde_json::Value> {
    std::fs::read_to_string(dir.join(format!("{name}.out")))
        .unwrap_or_default()
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect()
}

/// Polls `ok` every 200 ms for at most `limit`, failing with `what` and the nodes' logs.
fn wait(limit: Duration, what: &str, dir: &Path, mut ok: impl FnMut() -> bool) {
    let deadline = Instant::now() + limit;
    while !ok() {
        assert!(
            Instant::now() < deadline,
            "{what} (logs: {})",
            dir.display()
        );
        std::thread::sleep(Duration::from_millis(200));
    }
}

/// The newest policy version the watcher printed, and its sim and real transitions.
fn watched(dir: &Path) -> (u64, u64, u64) {
    lines(dir, "watcher").last().map_or((0, 0, 0), |p| {
        let n = |k: &str| p[k].as_u64().unwrap_or(0);
        (n("version"), n("sim_transitions"), n("real_transitions"))
    })
}

/// The newest policy version `worker` switched to.
fn worker_policy(dir: &Path, worker: &str) -> u64 {
    lines(dir, worker)
        .iter()
        .filter(|v| v["event"] == "policy")
        .filter_map(|v| v["version"].as_u64())
        .max()
        .unwrap_or(0)
}

/// SIGTERMs `child`, waits for a clean exit and returns its summary line.
fn summary(child: &mut ChildProc, dir: &Path) -> serde_json::Value {
    let status = child.stop(Duration::from_secs(45));
    let log = std::fs::read_to_string(dir.join(format!("{}.log", child.name))).unwrap_or_default();
    assert!(
        status.is_some_and(|s| s.success()),
        "{} did not exit cleanly ({status:?}): {log}",
        child.name
    );
    child
        .last_json_line(|v| v["event"] == "summary")
        .unwrap_or_else(|| panic!("no summary from {}", child.name))
}

#[test]
fn a_fleet_on_six_hosts_learns_over_slow_stalling_links_and_rejoins_after_a_partition() {
    let dir: PathBuf = std::env::temp_dir().join(format!("across-hosts-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let mut lab = Lab::new(&format!("sk{}", std::process::id()))
        .expect("this test needs network namespaces (root and iproute2)");
    let router = lab.host("router", 1).unwrap();
    let learner_host = lab.host("learner", 2).unwrap();
    let site_a = lab.host("sitea", 3).unwrap();
    let site_b = lab.host("siteb", 4).unwrap();
    let robot = lab.host("robot", 5).unwrap();
    let watcher = lab.host("watcher", 6).unwrap();
    robot.limit_rate(1000, 16 << 10, 500).unwrap();

    // The lab's CA, the router's certificate (its address in the subjectAltName), one
    // client certificate and password per node, and each node's client config for the
    // port it reaches the router on (direct, or one of the relays).
    let (ca_cert, ca) = Authority::new("lab-ca", &dir);
    let server = [ExtendedKeyUsagePurpose::ServerAuth];
    let router_cert = ca_cert.issue("router", &[&router.addr], &server, &dir, "router");
    let ids: Vec<&'static str> = NODES.iter().map(|n| n.split_once(':').unwrap().1).collect();
    let creds = Credentials::for_users(&ids);
    let config = |id: &'static str, port: u16| {
        let cert = ca_cert.issue(id, &[], &[ExtendedKeyUsagePurpose::ClientAuth], &dir, id);
        let host = format!("{}:{port}", router.addr);
        client_config(&dir, id, &host, (id, creds.password(id)), &ca, &cert)
    };
    let users = dir.join("users.txt");
    creds.write_dictionary(&users, &ids);
    let router_config = dir.join("router.json5");
    let listen = format!("tls/{}:{ROUTER_PORT}", router.addr);
    let (users, ca_file) = (users.display().to_string(), ca.display().to_string());
    let (cert, key) = (
        router_cert.cert.display().to_string(),
        router_cert.key.display().to_string(),
    );
    write_router_config(
        &dir,
        &router_config,
        &["--fleet", FLEET, "--link", "tls", "--listen", &listen],
        &NODES,
        &[
            ("USERS_FILE", &users),
            ("CA_FILE", &ca_file),
            ("ROUTER_CERT_FILE", &cert),
            ("ROUTER_KEY_FILE", &key),
        ],
    );
    let mut nodes: Vec<ChildProc> = Vec::new();

    // Every node first, the router last.
    let state = dir.join("learner-state").display().to_string();
    let mut learner_args = strings(&["learner", "--env", "snake", "--id", "learner"]);
    learner_args.extend(client(&config("learner", ROUTER_PORT)));
    learner_args.extend(strings(&[
        "--state-dir",
        &state,
        "--publish-interval-ms",
        "200",
        "--ack-interval-ms",
        "300",
    ]));
    let mut learner = run(&learner_host, "learner", learner_args, &dir);
    let mut workers: Vec<ChildProc> = Vec::new();
    for (k, (site, ids)) in [(&site_a, SITE_A), (&site_b, SITE_B)]
        .into_iter()
        .enumerate()
    {
        for (i, id) in ids.iter().enumerate() {
            let seed = (10 * k + i).to_string();
            let mut a = strings(&["sim-worker", "--env", "snake", "--id", id, "--seed", &seed]);
            a.extend(client(&config(id, SITE_RELAY_PORT)));
            a.extend(strings(&[
                "--rate",
                "100",
                "--envs",
                "2",
                "--resend-after-ms",
                "1000",
                // After a partition a worker may have to reconnect before its last acks
                // come back: Zenoh closes a link blocked for 5 s, and TCP's backoff can hold
                // a link that long after it is up again.
                "--drain-ms",
                "30000",
            ]));
            workers.push(run(site, id, a, &dir));
        }
    }
    let bridge_config = dir.join("bridge.json");
    let json = serde_json::json!({
        "id": "pi",
        "stats_interval_ms": 200,
        "journal": { "dir": dir.join("journal") },
        "hardware": { "virtual": { "speedup": 5 } },
    });
    std::fs::write(&bridge_config, json.to_string()).unwrap();
    let mut bridge_args = strings(&[
        "robot-bridge",
        "--config",
        &bridge_config.display().to_string(),
    ]);
    bridge_args.extend(client(&config("pi", ROBOT_RELAY_PORT)));
    let mut bridge = run(&robot, "pi", bridge_args, &dir);
    let mut watch_args = strings(&["watch", "policy", "--json"]);
    watch_args.extend(client(&config("laptop", SITE_RELAY_PORT)));
    nodes.push(run(&watcher, "watcher", watch_args, &dir));

    std::thread::sleep(Duration::from_secs(2));
    for n in workers.iter_mut().chain([&mut learner, &mut bridge]) {
        assert!(n.exited().is_none(), "{} gave up before the router", n.name);
    }
    let to = |port: u16| format!("{}:{port}", router.addr);
    nodes.push(run(
        &router,
        "router",
        strings(&[
            "router",
            "--fleet",
            FLEET,
            "--zenoh-config",
            &router_config.display().to_string(),
        ]),
        &dir,
    ));
    let relay = |name: &str, port: u16, stall: &[&str]| {
        let mut a = strings(&[
            "relay",
            "--listen",
            &to(port),
            "--to",
            &to(ROUTER_PORT),
            "--delay-ms",
            "20",
            "--jitter-ms",
            "5",
        ]);
        a.extend(strings(stall));
        run(&router, name, a, &dir)
    };
    nodes.push(relay("site-relay", SITE_RELAY_PORT, &[]));
    nodes.push(relay(
        "robot-relay",
        ROBOT_RELAY_PORT,
        &["--stall-every-ms", "6000", "--stall-ms", "1000"],
    ));

    // Everyone connects: the watcher sees a policy resting on sim and real transitions.
    wait(
        Duration::from_secs(120),
        "no policy with both sim and real transitions",
        &dir,
        || {
            let (_, sim, real) = watched(&dir);
            sim > 0 && real > 0
        },
    );

    let t0 = Instant::now();
    println!("connected");
    // Site B is cut off for 10 s, then rejoins: a newer policy reaches both its workers.
    site_b.set_link(false).unwrap();
    std::thread::sleep(Duration::from_secs(10));
    let (at_restore, _, _) = watched(&dir);
    site_b.set_link(true).unwrap();
    wait(
        Duration::from_secs(60),
        "site B's workers never got a newer policy after the partition",
        &dir,
        || SITE_B.iter().all(|w| worker_policy(&dir, w) > at_restore),
    );
    println!("site B rejoined {:?} after the cut", t0.elapsed());
    let (_, sim_before, _) = watched(&dir);
    wait(
        Duration::from_secs(60),
        "learning did not go on after the partition",
        &dir,
        || watched(&dir).1 > sim_before,
    );

    // The watcher's link delays what it sees: no policy reaches it sooner than the link's
    // shortest one-way delay (15 ms) after the learner issued it (the first one it printed
    // came from `policy/latest`, issued before the watcher asked: left out).
    let mut ages: Vec<u64> = lines(&dir, "watcher")
        .iter()
        .skip(1)
        .filter_map(|p| p["age_ms"].as_u64())
        .collect();
    ages.sort_unstable();
    assert!(ages.len() >= 5, "the watcher saw {} policies", ages.len());
    assert!(
        ages[0] >= 15,
        "a policy arrived {} ms after it was issued",
        ages[0]
    );
    println!(
        "policy age at the watcher over the 20 ± 5 ms link: min {} ms, median {} ms, max {} ms ({} policies)",
        ages[0],
        ages[ages.len() / 2],
        ages[ages.len() - 1],
        ages.len()
    );

    // Exactly once: each sender's acknowledged transitions are what the learner counts.
    let (mut acked, mut resent) = (Vec::new(), Vec::new());
    for w in &mut workers {
        let s = summary(w, &dir);
        assert_eq!(s["buffered_batches"], 0, "{}: {s}", w.name);
        acked.push((w.name.clone(), s["acked_transitions"].as_u64().unwrap()));
        resent.push((w.name.clone(), s["batches_resent"].as_u64().unwrap()));
    }
    println!("workers stopped {:?} after the cut", t0.elapsed());
    let s = summary(&mut bridge, &dir);
    assert_eq!(s["buffered_batches"], 0, "pi: {s}");
    let real_acked = s["acked_transitions"].as_u64().unwrap();
    assert!(real_acked > 0, "the robot had nothing acknowledged: {s}");
    acked.push(("pi".to_owned(), real_acked));
    let l = summary(&mut learner, &dir);
    for (id, n) in &acked {
        assert_eq!(
            l["per_worker"][id].as_u64(),
            Some(*n),
            "{id}: the learner counts {} of {n} acknowledged transitions",
            l["per_worker"][id]
        );
    }
    let sim_acked: u64 = acked.iter().filter(|(id, _)| id != "pi").map(|a| a.1).sum();
    assert_eq!(l["sim_transitions"].as_u64(), Some(sim_acked), "{l}");
    assert_eq!(l["real_transitions"].as_u64(), Some(real_acked), "{l}");
    // And the model holds each sim transition once (a resend folded again would not show
    // in the counters above).
    assert_eq!(l["sim_count_total"].as_f64(), Some(sim_acked as f64), "{l}");
    println!("acknowledged and counted: {acked:?}; batches resent: {resent:?}");
    drop(nodes);
    drop(lab);
    std::fs::remove_dir_all(&dir).unwrap();
}
