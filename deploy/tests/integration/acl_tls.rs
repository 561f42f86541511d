//! The mutual-TLS router config `snakectl acl --link tls` writes and the shipped client
//! config (deploy/acl/client-tls.json5) with a
//! throwaway CA, certificates and passwords made at run time: a real `snakectl router`
//! process on `tls/127.0.0.1:PORT`, a real learner and sim worker that reach it only through
//! their TLS client configs, and in-test sessions of several identities. A role is granted
//! only to a certificate of the lab CA whose common name and username both are its node id; a
//! certificate of another CA, no certificate, or plain tcp gets no session at all.

use crate::common;

use common::acl::{
    count_received, forged_policy, put_controls, put_forged_batch, start_learner_and_worker,
    stop_and_check_the_learner, worker_versions, Lab, ALLOWED_VERSION,
};
use common::tls::{client_config, Authority, CertFiles};
use common::Cluster;
use keyexprs::runtime::ZenohArgs;
use keyexprs::{decode, FleetKeys, Policy, Source};
use rcgen::ExtendedKeyUsagePurpose;
use std::path::Path;
use std::time::{Duration, Instant};

const FLEET: &str = "acltls";

/// How long an identity the router must refuse is given to open a session.
const REFUSAL_WAIT: Duration = Duration::from_secs(10);

/// Opens a session from a client config file, as a node's `--zenoh-config` does.
async fn open(config: &Path) -> zenoh::Result<zenoh::Session> {
    common::tls::open(FLEET, config).await
}

/// The versions of the policies `sub` has received, and receives for `wait` more.
async fn policy_versions(sub: &PolicySubscriber, wait: Duration) -> Vec<u64> {
    let mut versions = Vec::new();
    let deadline = Instant::now() + wait;
    while let Ok(Ok(sample)) = tokio::time::timeout(
        deadline.saturating_duration_since(Instant::now()),
        sub.recv_async(),
    )
    .await
    {
        versions.push(
            decode::<Policy>(&sample.payload().to_bytes())
                .unwrap()
                .version,
        );
    }
    versions
}

type PolicySubscriber =
    zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>;

#[tokio::test(flavor = "multi_thread")]
async fn mutual_tls_admits_lab_certificates_and_keeps_the_acl() {
    let rig = Lab::new("tls", "acl-tls");
    let (creds, port) = (&rig.creds, rig.port);
    let (endpoint, dir) = (rig.endpoint.clone(), rig.dir.clone());

    let (lab, ca) = Authority::new("lab-ca", &dir);
    let (rogue, _) = Authority::new("rogue-ca", &dir);
    let router_cert = lab.issue(
        "router",
        &["127.0.0.1", "localhost"],
        &[ExtendedKeyUsagePurpose::ServerAuth],
        &dir,
        "router",
    );
    let client = [ExtendedKeyUsagePurpose::ClientAuth];
    let certs: Vec<(&str, CertFiles)> = ["learner", "w0", "control", "watcher"]
        .into_iter()
        .map(|node| (node, lab.issue(node, &[], &client, &dir, node)))
        .collect();
    let cert = |node: &str| &certs.iter().find(|(r, _)| *r == node).unwrap().1;
    let user = |node: &'static str| (node, creds.password(node));
    let config = |name: &str, node: &'static str| {
        client_config(
            &dir,
            name,
            &format!("127.0.0.1:{port}"),
            user(node),
            &ca,
            cert(node),
        )
    };

    let _router = rig.start_router(
        FLEET,
        &[
            ("CA_FILE", &ca.display().to_string()),
            ("ROUTER_CERT_FILE", &router_cert.cert.display().to_string()),
            ("ROUTER_KEY_FILE", &router_cert.key.display().to_string()),
        ],
    );

    // (a) Real nodes and a watcher, each through its own TLS client config: sim transitions
    // reach the learner, whose policies reach the watcher through policy/latest.
    let watcher = open(&config("watcher", "watcher")).await.unwrap();
    let c = Cluster::around(FLEET, endpoint.clone(), watcher);
    let sim_cfg = config("w0", "w0");
    let (mut learner, mut w0) =
        start_learner_and_worker(&c, &config("learner", "learner"), &sim_cfg).await;

    // (c, d) No session without a certificate of the lab CA, and none over plain tcp, even
    // with the right password (the sim's config, cert and password opened a session above).
    let impostor_cert = rogue.issue("learner", &[], &client, &dir, "impostor");
    let impostor = client_config(
        &dir,
        "impostor",
        &format!("127.0.0.1:{port}"),
        user("learner"),
        &ca,
        &impostor_cert,
    );
    let mut no_cert = zenoh::Config::from_file(&sim_cfg).unwrap();
    no_cert
        .insert_json5("transport/link/tls/enable_mtls", "false")
        .unwrap();
    let plain_tcp = ZenohArgs {
        fleet: FLEET.into(),
        connect: vec![format!("tcp/127.0.0.1:{port}")],
        zenoh_config: Some(sim_cfg.clone()),
        ..ZenohArgs::default()
    }
    .config()
    .unwrap();
    let refused = [
        (
            "a certificate of another CA",
            zenoh::Config::from_file(&impostor).unwrap(),
        ),
        ("no client certificate", no_cert),
        ("plain tcp", plain_tcp),
    ];
    for (what, mut cfg) in refused {
        // Every shipped config waits for ever for a router that accepts it (and Zenoh's
        // open blocks its thread): a refused identity must give up to be seen refused.
        cfg.insert_json5("connect/timeout_ms", "3000").unwrap();
        let started = Instant::now();
        let why = match tokio::time::timeout(REFUSAL_WAIT, zenoh::open(cfg)).await {
            Ok(Ok(_)) => panic!("a client with {what} opened a session"),
            Ok(Err(e)) => e.to_string(),
            Err(_) => format!("no session within {REFUSAL_WAIT:?}"),
        };
        eprintln!("{what}: refused in {:?}: {why}", started.elapsed());
    }

    // (b) Valid certificates without the role for the key: a watcher and a sim worker try to
    // publish policies and transitions they may not; so does a client holding the learner's
    // password but the watcher's certificate (it matches no subject: everything is denied).
    let keys = FleetKeys::new(FLEET).unwrap();
    let sim = open(&config("control", "control")).await.unwrap();
    let mixed_cfg = client_config(
        &dir,
        "mixed",
        &format!("127.0.0.1:{port}"),
        user("learner"),
        &ca,
        cert("watcher"),
    );
    let mixed = open(&mixed_cfg).await.unwrap();
    let learner_user = open(&config("learner-session", "learner")).await.unwrap();
    // Every policy a sim-role subscriber is handed (the worker reports only those it
    // switches to, and may skip one superseded at once).
    let sim_reader = open(&config("control-reader", "control")).await.unwrap();
    let sim_sub = sim_reader.declare_subscriber(keys.policy()).await.unwrap();
    // Nor is it handed policies (another session: a session's own puts reach its own
    // subscribers without the router).
    let mixed_reader = open(&mixed_cfg).await.unwrap();
    let mixed_sub = mixed_reader
        .declare_subscriber(keys.policy())
        .await
        .unwrap();
    // A fresh client drops puts until the router has told it who subscribes: give every
    // session, intruders and controls alike, the same time to learn it.
    tokio::time::sleep(Duration::from_millis(500)).await;
    let forbidden = 1_000_000_000;
    let policy_puts = [
        (&c.session, forbidden),
        (&sim, forbidden + 1),
        (&mixed, forbidden + 2),
    ];
    for (session, version) in policy_puts {
        session
            .put(keys.policy(), forged_policy(FLEET, version))
            .await
            .unwrap();
    }
    let intruders = [
        (&c.session, Source::Sim, "intruder"),
        (&sim, Source::Real, "intruder2"),
        (&mixed, Source::Sim, "intruder3"),
    ];
    for (session, source, worker) in intruders {
        put_forged_batch(session, FLEET, source, worker).await;
    }

    // Controls: the same payloads from sessions whose certificate and user name the role.
    put_controls(&c, &sim, &learner_user).await;
    let handed = policy_versions(&sim_sub, Duration::from_millis(300)).await;
    assert!(handed.contains(&ALLOWED_VERSION), "{handed:?}");
    let versions = worker_versions(&c, "w0");
    assert!(
        !(forbidden..=forbidden + 2).any(|v| versions.contains(&v) || handed.contains(&v)),
        "an unauthorised policy reached a sim worker: {versions:?} {handed:?}"
    );
    assert_eq!(
        count_received(&mixed_sub, Duration::from_millis(300)).await,
        0,
        "a client matching no subject was handed policies"
    );

    stop_and_check_the_learner(
        &c,
        &mut learner,
        &mut w0,
        &["intruder", "intruder2", "intruder3"],
        0,
    );
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_dir_all(&c.dir);
}
