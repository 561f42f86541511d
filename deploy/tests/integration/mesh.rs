//! Two sites, two routers: a mesh over mutual TLS with the access-control lists
//! `snakectl acl --site` writes, and throwaway certificates and passwords made at run time.
//!
//! Site A (the hub) has a real `snakectl router` and the learner; site B has its own router,
//! which dials A's through `snakectl relay` (20 ± 5 ms of one-way delay), and two real sim
//! workers that reach only B's router. What must hold:
//! - the workers at site B learn from the learner at site A: their transitions reach it
//!   through both routers, its policies reach them, and every acknowledged transition is
//!   counted exactly once;
//! - the hub grants site B's router only site B's nodes' rules: a compromised site-B router
//!   (a session holding B's router certificate and password) cannot publish a policy or
//!   speak for a site-A node, but may speak for a site-B node (the control).
//!
//! On loopback (127.0.0.1), with explicit endpoints and no scouting.

use crate::common;

use common::acl::{
    fresh_dir, put_forged_batch, spawn_node, start_router, worker_versions, write_router_config,
    Credentials, FORGED_TRANSITIONS,
};
use common::tls::{client_config, open, Authority, CertFiles};
use common::{snakectl, Cluster};
use keyexprs::runtime::{free_port, ChildProc};
use keyexprs::{decode, Policy, Source};
use rcgen::ExtendedKeyUsagePurpose;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

const FLEET: &str = "mesh";

/// The roster: `a0` and `bctl` are sessions of this test, the rest real processes.
const NODES: [&str; 5] = [
    "learner:learner@site-a",
    "sim:a0@site-a",
    "sim:b0@site-b",
    "sim:b1@site-b",
    "sim:bctl@site-b",
];
const WORKERS: [&str; 2] = ["b0", "b1"];

/// A site's router: its certificate, config and endpoint.
struct Site {
    name: &'static str,
    port: u16,
    cert: CertFiles,
}

impl Site {
    fn endpoint(&self) -> String {
        format!("tls/127.0.0.1:{}", self.port)
    }
}

/// The config of `site`'s router, written by a real `snakectl acl --site`, with its
/// dictionary of `users` and the placeholders replaced by `subs`.
fn site_config(
    dir: &Path,
    site: &Site,
    creds: &Credentials,
    users: &[&str],
    subs: &[(&str, &str)],
) -> PathBuf {
    let users_file = dir.join(format!("{}-users.txt", site.name));
    creds.write_dictionary(&users_file, users);
    let (users_file, cert, key) = (
        users_file.display().to_string(),
        site.cert.cert.display().to_string(),
        site.cert.key.display().to_string(),
    );
    let mut all = vec![
        ("USERS_FILE", users_file.as_str()),
        ("ROUTER_CERT_FILE", cert.as_str()),
        ("ROUTER_KEY_FILE", key.as_str()),
    ];
    all.extend_from_slice(subs);
    let out = dir.join(format!("{}.json5", site.name));
    let endpoint = site.endpoint();
    let args = [
        "--fleet", FLEET, "--link", "tls", "--site", site.name, "--listen", &endpoint,
    ];
    write_router_config(dir, &out, &args, &NODES, &all);
    out
}

/// Waits (bounded by `limit`) until `ok` holds, polling every 100 ms.
async fn wait_until(limit: Duration, what: &str, mut ok: impl FnMut() -> bool) {
    let deadline = Instant::now() + limit;
    while !ok() {
        assert!(Instant::now() < deadline, "{what}");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

#[tokio::test(flavor = "multi_thread")]
async fn workers_at_one_site_learn_from_the_learner_at_another_through_two_routers() {
    let dir = fresh_dir("mesh");
    let creds = Credentials::for_users(&["learner", "a0", "b0", "b1", "bctl", "site-b"]);
    let (lab, ca) = Authority::new("lab-ca", &dir);
    let both = [
        ExtendedKeyUsagePurpose::ServerAuth,
        ExtendedKeyUsagePurpose::ClientAuth,
    ];
    let router = |name: &'static str| Site {
        name,
        port: free_port().unwrap(),
        cert: lab.issue(name, &["127.0.0.1"], &both, &dir, name),
    };
    let (a, b) = (router("site-a"), router("site-b"));
    let relay_port = free_port().unwrap();

    let ca_file = ca.display().to_string();
    let hub = format!("127.0.0.1:{relay_port}");
    let password = creds.password("site-b").to_owned();
    let a_config = site_config(
        &dir,
        &a,
        &creds,
        &["learner", "a0", "site-b"],
        &[("CA_FILE", &ca_file)],
    );
    let b_config = site_config(
        &dir,
        &b,
        &creds,
        &["b0", "b1", "bctl"],
        &[
            ("CA_FILE", &ca_file),
            ("HUB_ROUTER_HOST:7447", &hub),
            ("ROUTER_PASSWORD", &password),
        ],
    );
    let mut processes: Vec<ChildProc> = vec![
        start_router("router-a", &a_config, &a.endpoint(), a.port, &dir),
        start_router("router-b", &b_config, &b.endpoint(), b.port, &dir),
    ];
    let relay = [
        "relay".to_owned(),
        "--listen".into(),
        hub.clone(),
        "--to".into(),
        format!("127.0.0.1:{}", a.port),
        "--delay-ms".into(),
        "20".into(),
        "--jitter-ms".into(),
        "5".into(),
    ];
    processes.push(ChildProc::spawn("relay", snakectl(), &relay, &dir).unwrap());

    // Each node's own TLS client config, for its own site's router.
    let node_cert = |id: &str| lab.issue(id, &[], &[ExtendedKeyUsagePurpose::ClientAuth], &dir, id);
    let config = |id: &'static str, site: &Site| {
        let host = format!("127.0.0.1:{}", site.port);
        let cert = node_cert(id);
        client_config(&dir, id, &host, (id, creds.password(id)), &ca, &cert)
    };
    let a0 = open(FLEET, &config("a0", &a)).await.unwrap();
    let c = Cluster::around(FLEET, a.endpoint(), a0);
    let mut learner = spawn_node(
        &c,
        "learner",
        &config("learner", &a),
        "learner",
        &["--publish-interval-ms", "100", "--ack-interval-ms", "200"],
    );
    let mut workers: Vec<ChildProc> = WORKERS
        .iter()
        .map(|id| {
            let cfg = config(id, &b);
            spawn_node(
                &c,
                id,
                &cfg,
                "sim-worker",
                &["--id", id, "--rate", "300", "--envs", "2"],
            )
        })
        .collect();

    // Site B's transitions reach the learner at site A (there is no worker at A) and its
    // policies reach both workers at B.
    let first = c
        .wait_policy(Duration::from_secs(60), |p| p.sim_transitions > 0)
        .await;
    println!(
        "policy {} rests on {} sim transitions from site B",
        first.version, first.sim_transitions
    );
    wait_until(
        Duration::from_secs(30),
        "a policy never reached both workers at site B",
        || {
            WORKERS
                .iter()
                .all(|w| worker_versions(&c, w).iter().any(|v| *v >= first.version))
        },
    )
    .await;

    // A compromised site-B router: B's certificate and password, straight to the hub.
    let rogue_cfg = client_config(
        &dir,
        "rogue-site-b",
        &format!("127.0.0.1:{}", a.port),
        ("site-b", &password),
        &ca,
        &b.cert,
    );
    let rogue = open(FLEET, &rogue_cfg).await.unwrap();
    let policies = c.session.declare_subscriber(c.keys.policy()).await.unwrap();
    tokio::time::sleep(Duration::from_millis(500)).await;
    let forged_version = 1_000_000_000;
    rogue
        .put(
            c.keys.policy(),
            common::acl::forged_policy(FLEET, forged_version),
        )
        .await
        .unwrap();
    put_forged_batch(&rogue, FLEET, Source::Sim, "a0").await;
    // The control: a site-B node's key, which B's router may speak for.
    put_forged_batch(&rogue, FLEET, Source::Sim, "bctl").await;
    let mut seen = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(1);
    while let Ok(Ok(s)) = tokio::time::timeout(
        deadline.saturating_duration_since(Instant::now()),
        policies.recv_async(),
    )
    .await
    {
        seen.push(decode::<Policy>(&s.payload().to_bytes()).unwrap().version);
    }
    assert!(
        !seen.is_empty(),
        "no policy reached site A's subscriber: the check proves nothing"
    );
    assert!(
        !seen.contains(&forged_version)
            && WORKERS
                .iter()
                .all(|w| !worker_versions(&c, w).contains(&forged_version)),
        "site B's router published a policy: {seen:?}"
    );

    // Exactly once across the mesh.
    let mut acked = Vec::new();
    for w in &mut workers {
        let s = c.summary(w);
        assert_eq!(s["buffered_batches"], 0, "{}: {s}", w.name);
        acked.push((w.name.clone(), s["acked_transitions"].as_u64().unwrap()));
    }
    let l = c.summary(&mut learner);
    let per = &l["per_worker"];
    for (id, n) in &acked {
        assert!(*n > 0, "{id} had nothing acknowledged");
        assert_eq!(
            per[id].as_u64(),
            Some(*n),
            "{id}: the learner counts {} of {n}",
            per[id]
        );
    }
    assert_eq!(
        per["bctl"].as_u64(),
        Some(FORGED_TRANSITIONS as u64),
        "the control: {l}"
    );
    assert!(
        per.get("a0").is_none(),
        "site B's router spoke for a site-A node: {l}"
    );
    let total: u64 = acked.iter().map(|a| a.1).sum::<u64>() + FORGED_TRANSITIONS as u64;
    assert_eq!(l["sim_transitions"].as_u64(), Some(total), "{l}");
    println!("acknowledged and counted once across the mesh: {acked:?}");
    drop(processes);
    let _ = std::fs::remove_dir_all(&dir);
}
