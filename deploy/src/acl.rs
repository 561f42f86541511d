//! The access-control list of one fleet, node by node: every node is its own Zenoh user
//! (its node id), and may put, read and announce only its own keys of its own fleet.
//!
//! | role | puts | reads (declares and is handed) |
//! |---|---|---|
//! | learner | `policy`, `ack/*`, `stats/learner/<id>` | `transitions/**`, `stats/**`; answers `policy/latest` |
//! | sim | `transitions/sim/<id>`, `stats/sim/<id>` | `policy`, `ack/<id>`; asks `policy/latest` |
//! | robot | `transitions/real/<id>`, `stats/robot/<id>` | `policy`, `ack/<id>`, `cmd/estop/*`, `pose/<id>`; asks `policy/latest` |
//! | pose | `pose/*` (motion capture) | nothing |
//! | operator | `cmd/estop/<id>` (the key names who) | what a watcher reads |
//! | watcher | nothing | everything of the fleet but the e-stop |
//!
//! Every key is under `snake/<fleet>/v1/`, and each node announces only its own
//! `alive/<role>/<id>` (operators and watchers as `alive/watcher/<id>`). Anything not listed
//! is denied, and no one but a robot is handed the e-stop. The key a batch arrives on names
//! its sender, and the learner refuses a batch that claims another (`key_mismatch`), so
//! together a node can speak only for itself.
//!
//! `snakectl acl` writes the router config from a roster; deploy/acl/router.json5 and
//! router-tls.json5 are its output for the example roster [`Roster::example`].

use keyexprs::{check_segment, FleetKeys, Role, Source};
use serde_json::{json, Value};
use std::fmt;
use std::str::FromStr;

/// What a node of the roster does.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NodeRole {
    /// The learner.
    Learner,
    /// A sim worker.
    Sim,
    /// A robot bridge.
    Robot,
    /// A localisation node (motion capture) that publishes poses.
    Pose,
    /// An operator: a watcher that may engage and release the e-stop.
    Operator,
    /// A watcher (`snakectl watch/status/top/record`, dashboards).
    Watcher,
}

impl NodeRole {
    const ALL: [NodeRole; 6] = [
        NodeRole::Learner,
        NodeRole::Sim,
        NodeRole::Robot,
        NodeRole::Pose,
        NodeRole::Operator,
        NodeRole::Watcher,
    ];

    /// The name on the command line.
    pub fn as_str(self) -> &'static str {
        match self {
            NodeRole::Learner => "learner",
            NodeRole::Sim => "sim",
            NodeRole::Robot => "robot",
            NodeRole::Pose => "pose",
            NodeRole::Operator => "operator",
            NodeRole::Watcher => "watcher",
        }
    }

    /// The role of its liveliness token, if it declares one.
    fn alive_role(self) -> Option<Role> {
        match self {
            NodeRole::Learner => Some(Role::Learner),
            NodeRole::Sim => Some(Role::Sim),
            NodeRole::Robot => Some(Role::Robot),
            NodeRole::Pose => None,
            NodeRole::Operator | NodeRole::Watcher => Some(Role::Watcher),
        }
    }
}

/// One node of the roster: `role:id`, its id also its Zenoh username.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Node {
    /// What it does.
    pub role: NodeRole,
    /// Its node id (the last segment of its keys) and username.
    pub id: String,
}

impl FromStr for Node {
    type Err = String;

    fn from_str(s: &str) -> Result<Node, String> {
        let (role, id) = s
            .split_once(':')
            .ok_or_else(|| format!("{s:?}: write a node as ROLE:ID, such as sim:w0"))?;
        let role = NodeRole::ALL
            .into_iter()
            .find(|r| r.as_str() == role)
            .ok_or_else(|| {
                format!("{role:?}: the roles are learner, sim, robot, pose, operator, watcher")
            })?;
        check_segment("node id", id).map_err(|e| e.to_string())?;
        Ok(Node {
            role,
            id: id.to_owned(),
        })
    }
}

impl fmt::Display for Node {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}:{}", self.role.as_str(), self.id)
    }
}

/// How nodes reach the router.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Link {
    /// TCP with user/password: for loopback or a closed lab network only (the traffic is
    /// not encrypted).
    Tcp,
    /// Mutual TLS plus user/password: a node is granted its rules only when its client
    /// certificate's common name and its username both are its node id.
    Tls,
}

impl Link {
    /// The endpoint scheme (and the `--link` value): `tcp` or `tls`.
    pub fn scheme(self) -> &'static str {
        match self {
            Link::Tcp => "tcp",
            Link::Tls => "tls",
        }
    }
}

/// The nodes of one fleet.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Roster {
    keys: FleetKeys,
    nodes: Vec<Node>,
}

impl Roster {
    /// The roster of `fleet`; every id at most once (it is a username).
    pub fn new(fleet: &str, nodes: Vec<Node>) -> anyhow::Result<Roster> {
        let keys = FleetKeys::new(fleet)?;
        for (i, n) in nodes.iter().enumerate() {
            anyhow::ensure!(
                !nodes[..i].iter().any(|m| m.id == n.id),
                "node id {:?} stands twice in the roster: each id is one username",
                n.id
            );
        }
        anyhow::ensure!(!nodes.is_empty(), "the roster names no node");
        Ok(Roster { keys, nodes })
    }

    /// The roster the shipped configs are written for: fleet `lab`, learner `learner`, sim
    /// workers `w0` and `w1`, robot `pi`, motion capture `mocap`, operator `operator` and
    /// watcher `watcher`.
    pub fn example() -> Roster {
        let nodes = [
            "learner:learner",
            "sim:w0",
            "sim:w1",
            "robot:pi",
            "pose:mocap",
            "operator:operator",
            "watcher:watcher",
        ];
        let nodes = nodes
            .iter()
            .map(|n| n.parse().expect("a valid node"))
            .collect();
        Roster::new("lab", nodes).expect("a valid roster")
    }

    /// The command line that writes this roster's router config.
    pub fn command_line(&self, link: Link) -> String {
        let mut line = format!("snakectl acl --fleet {}", self.keys.fleet());
        for n in &self.nodes {
            line += &format!(" --node {n}");
        }
        line + " --link " + link.scheme()
    }

    /// The `access_control` section of the router config.
    pub fn access_control(&self, link: Link) -> anyhow::Result<Value> {
        let k = &self.keys;
        let mut rules = vec![
            rule(
                "see_declarations",
                &[
                    "declare_subscriber",
                    "declare_queryable",
                    "liveliness_token",
                    "reply",
                ],
                "egress",
                "allow",
                vec![k.all()],
            ),
            rule(
                "ask_liveliness",
                &["declare_liveliness_subscriber", "liveliness_query"],
                "ingress",
                "allow",
                vec![k.all_alive()],
            ),
            // Deny wins over allow: nobody but a robot is handed the e-stop.
            rule(
                "estop_is_for_robots",
                &["put"],
                "egress",
                "deny",
                vec![k.all_estops()],
            ),
        ];
        let (mut subjects, mut policies) = (Vec::new(), Vec::new());
        for n in &self.nodes {
            let own = self.node_rules(n)?;
            let mut names: Vec<Value> = vec![json!("see_declarations")];
            if n.role != NodeRole::Pose {
                names.push(json!("ask_liveliness"));
            }
            if n.role != NodeRole::Robot {
                names.push(json!("estop_is_for_robots"));
            }
            names.extend(own.iter().map(|r| r["id"].clone()));
            rules.extend(own);
            let mut subject = json!({ "id": n.id, "usernames": [n.id] });
            if link == Link::Tls {
                subject["cert_common_names"] = json!([n.id]);
            }
            subjects.push(subject);
            policies.push(json!({ "id": n.id, "subjects": [n.id], "rules": names }));
        }
        Ok(json!({
            "enabled": true,
            "default_permission": "deny",
            "rules": rules,
            "subjects": subjects,
            "policies": policies,
        }))
    }

    /// The rules of node `n` alone, named `<id>:<what>`.
    fn node_rules(&self, n: &Node) -> anyhow::Result<Vec<Value>> {
        let (k, id) = (&self.keys, n.id.as_str());
        let (puts, reads) = match n.role {
            NodeRole::Learner => (
                vec![k.policy(), k.all_acks(), k.stats(Role::Learner, id)?],
                vec![k.all_transitions(), k.all_stats()],
            ),
            NodeRole::Sim => (
                vec![k.transitions(Source::Sim, id)?, k.stats(Role::Sim, id)?],
                vec![k.policy(), k.ack(id)?],
            ),
            NodeRole::Robot => (
                vec![k.transitions(Source::Real, id)?, k.stats(Role::Robot, id)?],
                vec![k.policy(), k.ack(id)?, k.all_estops(), k.pose(id)?],
            ),
            NodeRole::Pose => (vec![k.all_poses()], vec![]),
            NodeRole::Operator => (vec![k.estop(id)?], vec![k.all()]),
            NodeRole::Watcher => (vec![], vec![k.all()]),
        };
        let name = |what: &str| format!("{id}:{what}");
        let mut out = Vec::new();
        if !puts.is_empty() {
            out.push(rule(&name("puts"), &["put"], "ingress", "allow", puts));
        }
        if !reads.is_empty() {
            let declares: &[&str] = match n.role {
                NodeRole::Operator | NodeRole::Watcher => &["declare_subscriber", "query"],
                _ => &["declare_subscriber"],
            };
            out.push(rule(
                &name("reads"),
                declares,
                "ingress",
                "allow",
                reads.clone(),
            ));
            out.push(rule(&name("receives"), &["put"], "egress", "allow", reads));
        }
        match n.role {
            NodeRole::Learner => {
                let latest = vec![k.policy_latest()];
                let answers = &["declare_queryable", "reply"];
                out.push(rule(
                    &name("answers"),
                    answers,
                    "ingress",
                    "allow",
                    latest.clone(),
                ));
                out.push(rule(
                    &name("is_asked"),
                    &["query"],
                    "egress",
                    "allow",
                    latest,
                ));
            }
            NodeRole::Sim | NodeRole::Robot => {
                let latest = vec![k.policy_latest()];
                out.push(rule(&name("asks"), &["query"], "ingress", "allow", latest));
            }
            _ => {}
        }
        if let Some(role) = n.role.alive_role() {
            let token = vec![k.alive(role, id)?];
            out.push(rule(
                &name("token"),
                &["liveliness_token"],
                "ingress",
                "allow",
                token,
            ));
        }
        Ok(out)
    }

    /// The whole router config as JSON5 text: listening on `listen`, user/password from
    /// `USERS_FILE` and, for TLS, the certificate placeholders `CA_FILE`, `ROUTER_CERT_FILE`
    /// and `ROUTER_KEY_FILE` (replace them; see deploy/README.md).
    pub fn router_config(&self, link: Link, listen: &str) -> anyhow::Result<String> {
        let mut transport = json!({
            "auth": { "usrpwd": { "dictionary_file": "USERS_FILE" } },
            "link": { "rx": { "max_message_size": keyexprs::runtime::MAX_MESSAGE_BYTES } },
        });
        if link == Link::Tls {
            transport["link"]["tls"] = json!({
                "root_ca_certificate": "CA_FILE",
                "listen_certificate": "ROUTER_CERT_FILE",
                "listen_private_key": "ROUTER_KEY_FILE",
                "enable_mtls": true,
            });
        }
        let config = json!({
            "mode": "router",
            "listen": { "endpoints": [listen] },
            "scouting": { "multicast": { "enabled": false }, "gossip": { "enabled": false } },
            "transport": transport,
            "access_control": self.access_control(link)?,
        });
        let nodes: Vec<String> = self.nodes.iter().map(Node::to_string).collect();
        let placeholders = match link {
            Link::Tcp => "// Replace USERS_FILE with the `user:password` file (mode 600).\n",
            Link::Tls => {
                "// Replace USERS_FILE with the `user:password` file (mode 600), CA_FILE with the\n\
                 // lab CA's certificate, ROUTER_CERT_FILE and ROUTER_KEY_FILE with this router's\n\
                 // certificate (the router host in its subjectAltName) and key (mode 600).\n"
            }
        };
        let mut text = format!(
            "// The Zenoh router of fleet {fleet:?}, written by\n//   {line}\n\
             // Nodes (each its own user: its id): {nodes}.\n{placeholders}\
             // Every node is a client of this router. What each role may do: deploy/src/acl.rs.\n",
            fleet = self.keys.fleet(),
            line = self.command_line(link),
            nodes = nodes.join(", "),
        );
        text += &serde_json::to_string_pretty(&config)?;
        text.push('\n');
        Ok(text)
    }
}

/// One ACL rule.
fn rule(id: &str, messages: &[&str], flow: &str, permission: &str, keys: Vec<String>) -> Value {
    json!({
        "id": id,
        "messages": messages,
        "flows": [flow],
        "permission": permission,
        "key_exprs": keys,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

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
        let acl = Roster::example().access_control(Link::Tcp).unwrap();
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
        for (file, link) in [("router.json5", Link::Tcp), ("router-tls.json5", Link::Tls)] {
            let listen = format!("{}/0.0.0.0:7447", link.scheme());
            let written = Roster::example().router_config(link, &listen).unwrap();
            let shipped = std::fs::read_to_string(dir.join(file)).unwrap();
            assert!(
                shipped == written,
                "deploy/acl/{file} is stale: rewrite it with `{} --out deploy/acl/{file}`",
                Roster::example().command_line(link)
            );
        }
    }

    #[test]
    fn tls_subjects_bind_the_certificate_to_the_node() {
        let acl = Roster::example().access_control(Link::Tls).unwrap();
        for s in acl["subjects"].as_array().unwrap() {
            assert_eq!(s["usernames"], s["cert_common_names"]);
            assert_eq!(s["usernames"], json!([s["id"]]));
        }
    }
}
