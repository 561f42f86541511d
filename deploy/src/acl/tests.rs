//! The roster's rules, read back from the JSON it writes.

use super::*;
use serde_json::Value;

fn rules_of(acl: &Value, policy: &str) -> Vec<Value> {
    let names = acl["policies"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["id"] == policy)
        .unwrap()["rules"]
        .clone();
    let all = acl["rules"].as_array().unwrap();
    names
        .as_array()
        .unwrap()
        .iter()
        .map(|n| all.iter().find(|r| &r["id"] == n).unwrap().clone())
        .collect()
}

/// Every key `node` may put.
fn puts(acl: &Value, node: &str) -> Vec<String> {
    rules_of(acl, node)
        .iter()
        .filter(|r| r["messages"] == json!(["put"]) && r["flows"] == json!(["ingress"]))
        .flat_map(|r| r["key_exprs"].as_array().unwrap().clone())
        .map(|k| k.as_str().unwrap().to_owned())
        .collect()
}

#[test]
fn each_node_puts_only_its_own_keys_of_its_fleet() {
    let acl = Roster::example().access_control(Link::Tcp, None).unwrap();
    assert_eq!(
        puts(&acl, "w0"),
        [
            "snake/lab/v1/transitions/sim/w0",
            "snake/lab/v1/stats/sim/w0"
        ]
    );
    assert_eq!(
        puts(&acl, "pi"),
        [
            "snake/lab/v1/transitions/real/pi",
            "snake/lab/v1/stats/robot/pi"
        ]
    );
    assert_eq!(puts(&acl, "mocap"), ["snake/lab/v1/pose/*"]);
    assert_eq!(puts(&acl, "operator"), ["snake/lab/v1/cmd/estop/operator"]);
    assert!(puts(&acl, "watcher").is_empty());
    let text = acl.to_string();
    assert!(
        !text.contains("snake/*") && !text.contains("\"snake/**\""),
        "{text}"
    );
    // A sim worker reads its own acks only.
    let reads: Vec<Value> = rules_of(&acl, "w1")
        .into_iter()
        .filter(|r| r["id"] == "w1:reads")
        .collect();
    assert_eq!(
        reads[0]["key_exprs"],
        json!(["snake/lab/v1/policy", "snake/lab/v1/ack/w1"])
    );
    // The e-stop deny applies to everyone but the robot.
    for node in ["learner", "w0", "mocap", "operator", "watcher"] {
        assert!(rules_of(&acl, node)
            .iter()
            .any(|r| r["id"] == "estop_is_for_robots"));
    }
    assert!(!rules_of(&acl, "pi")
        .iter()
        .any(|r| r["id"] == "estop_is_for_robots"));
}

#[test]
fn a_bad_roster_is_refused_with_a_reason() {
    for bad in ["w0", "robots:pi", "sim:", "sim:a/b", "sim:*"] {
        assert!(bad.parse::<Node>().is_err(), "{bad}");
    }
    let twice = vec!["sim:w0".parse().unwrap(), "robot:w0".parse().unwrap()];
    let err = Roster::new("lab", twice).unwrap_err().to_string();
    assert!(err.contains("twice"), "{err}");
    assert!(Roster::new("lab/x", vec!["sim:w0".parse().unwrap()]).is_err());
}

#[test]
fn the_shipped_router_configs_are_what_snakectl_acl_writes() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("acl");
    let shipped = [
        ("router.json5", Roster::example(), Link::Tcp, None),
        ("router-tls.json5", Roster::example(), Link::Tls, None),
        (
            "site-a.json5",
            Roster::mesh_example(),
            Link::Tls,
            Some("site-a"),
        ),
        (
            "site-b.json5",
            Roster::mesh_example(),
            Link::Tls,
            Some("site-b"),
        ),
    ];
    for (file, roster, link, site) in shipped {
        let listen = format!("{}/0.0.0.0:7447", link.scheme());
        let written = roster.router_config(link, &listen, site).unwrap();
        let on_disk = std::fs::read_to_string(dir.join(file)).unwrap_or_default();
        assert!(
            on_disk == written,
            "deploy/acl/{file} is stale: rewrite it with `{} --out deploy/acl/{file}`",
            roster.command_line(link, site)
        );
    }
}

/// The subject `id` of `acl`.
fn subject<'a>(acl: &'a Value, id: &str) -> &'a Value {
    acl["subjects"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["id"] == id)
        .unwrap_or_else(|| panic!("no subject {id}"))
}

#[test]
fn a_site_router_speaks_only_for_its_own_sites_nodes() {
    let mesh = Roster::mesh_example();
    assert_eq!(mesh.sites(), ["site-a", "site-b"]);
    assert_eq!(mesh.hub(), Some("site-a"));
    let at_hub = mesh.access_control(Link::Tls, Some("site-a")).unwrap();
    let at_b = mesh.access_control(Link::Tls, Some("site-b")).unwrap();
    // The hub holds its own nodes to their keys, and site B's router to site B's nodes'.
    let keys = |ids: &[&str]| -> Vec<String> {
        let kinds = ["transitions/sim", "stats/sim"];
        let each = |id: &&str| kinds.map(|k| format!("snake/lab/v1/{k}/{id}"));
        ids.iter().flat_map(each).collect()
    };
    assert_eq!(puts(&at_hub, "a0"), keys(&["a0"]));
    assert_eq!(puts(&at_hub, "site-b"), keys(&["b0", "b1"]));
    assert_eq!(
        subject(&at_hub, "site-b"),
        &json!({ "id": "site-b", "usernames": ["site-b"], "cert_common_names": ["site-b"] })
    );
    // Site B's router has no subject for a hub-side node, and knows the hub's router by its
    // certificate alone (it dials the hub, which shows no username).
    assert!(at_b["subjects"]
        .as_array()
        .unwrap()
        .iter()
        .all(|s| s["id"] != "a0"));
    assert_eq!(
        subject(&at_b, "site-a"),
        &json!({ "id": "site-a", "cert_common_names": ["site-a"] })
    );
    let from_hub = puts(&at_b, "site-a");
    for key in [
        "policy",
        "ack/**",
        "transitions/sim/a0",
        "cmd/estop/operator",
        "pose/*",
    ] {
        assert!(
            from_hub.contains(&format!("snake/lab/v1/{key}")),
            "{key}: {from_hub:?}"
        );
    }
    assert!(
        !from_hub
            .iter()
            .any(|k| k.contains("/b0") || k.contains("/b1")),
        "{from_hub:?}"
    );
    // The e-stop: site B has no robot, so the hub hands it none; the robot is behind the
    // hub, so site B's router hands the hub's router the e-stops of site B's operators.
    let denied = |acl: &Value, s: &str| {
        rules_of(acl, s)
            .iter()
            .any(|r| r["id"] == "estop_is_for_robots")
    };
    assert!(denied(&at_hub, "site-b"));
    assert!(!denied(&at_b, "site-a"));
    assert!(!denied(&at_hub, "pi"));
}

#[test]
fn a_bad_mesh_is_refused_with_a_reason() {
    let roster = |nodes: &[&str]| {
        Roster::new("lab", nodes.iter().map(|n| n.parse().unwrap()).collect())
            .map_err(|e| e.to_string())
    };
    for (nodes, why) in [
        (&["learner:l@a", "sim:w0"][..], "names no site"),
        (&["learner:l@a", "sim:b@b"][..], "named like a node"),
        (&["learner:l@a", "learner:m@b"][..], "one site, the hub"),
        (&["sim:w0@a", "sim:w1@b"][..], "needs a learner"),
    ] {
        let err = roster(nodes).unwrap_err();
        assert!(err.contains(why), "{nodes:?}: {err}");
    }
    assert!("sim:w0@".parse::<Node>().is_err());
    assert!("sim:w0@a/b".parse::<Node>().is_err());
    let mesh = Roster::mesh_example();
    let listen = "tls/0.0.0.0:7447";
    for (link, site, why) in [
        (Link::Tls, None, "--site"),
        (Link::Tls, Some("site-c"), "not in the roster"),
        (Link::Tcp, Some("site-b"), "--link tls"),
    ] {
        let err = mesh
            .router_config(link, listen, site)
            .unwrap_err()
            .to_string();
        assert!(err.contains(why), "{site:?}: {err}");
    }
    let err = Roster::example()
        .router_config(Link::Tls, listen, Some("site-a"))
        .unwrap_err()
        .to_string();
    assert!(err.contains("not in the roster"), "{err}");
}

#[test]
fn tls_subjects_bind_the_certificate_to_the_node() {
    let acl = Roster::example().access_control(Link::Tls, None).unwrap();
    for s in acl["subjects"].as_array().unwrap() {
        assert_eq!(s["usernames"], s["cert_common_names"]);
        assert_eq!(s["usernames"], json!([s["id"]]));
    }
}
