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
//! **Two or more sites** (`ROLE:ID@SITE`): each site has its own router, and the router of
//! every site dials the hub, the learner's site (a star). Each router holds its own nodes
//! to their own keys; the hub grants another site's router the rules of that site's nodes
//! only, and a site's router grants the hub's router the rules of every node elsewhere.
//! A mesh runs over mutual TLS: the hub is dialled and shows only its certificate, whose
//! common name is the hub's site name. The rules themselves are in [`rules`].
//!
//! `snakectl acl` writes the router config from a roster; deploy/acl/router.json5 and
//! router-tls.json5 are its output for the example roster [`Roster::example`], and
//! deploy/acl/site-a.json5 and site-b.json5 for the two sites of [`Roster::mesh_example`].

mod rules;

use keyexprs::{check_segment, FleetKeys, Role};
use serde_json::json;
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

/// One node of the roster: `role:id`, or `role:id@site` in a mesh; its id is also its Zenoh
/// username.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Node {
    /// What it does.
    pub role: NodeRole,
    /// Its node id (the last segment of its keys) and username.
    pub id: String,
    /// The site whose router it is a client of, in a mesh.
    pub site: Option<String>,
}

impl FromStr for Node {
    type Err = String;

    fn from_str(s: &str) -> Result<Node, String> {
        let (role, id) = s.split_once(':').ok_or_else(|| {
            format!("{s:?}: write a node as ROLE:ID or ROLE:ID@SITE, such as sim:w0@site-b")
        })?;
        let (id, site) = match id.split_once('@') {
            Some((id, site)) => {
                check_segment("site", site).map_err(|e| e.to_string())?;
                (id, Some(site.to_owned()))
            }
            None => (id, None),
        };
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
            site,
        })
    }
}

impl fmt::Display for Node {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}:{}", self.role.as_str(), self.id)?;
        match &self.site {
            Some(site) => write!(f, "@{site}"),
            None => Ok(()),
        }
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
    /// The roster of `fleet`; every id at most once (it is a username). In a mesh every node
    /// names its site, no site is named like a node (a site's name is its router's
    /// username), and the learners stand at one site, the hub.
    pub fn new(fleet: &str, nodes: Vec<Node>) -> anyhow::Result<Roster> {
        let keys = FleetKeys::new(fleet)?;
        anyhow::ensure!(!nodes.is_empty(), "the roster names no node");
        for (i, n) in nodes.iter().enumerate() {
            anyhow::ensure!(
                !nodes[..i].iter().any(|m| m.id == n.id),
                "node id {:?} stands twice in the roster: each id is one username",
                n.id
            );
        }
        let roster = Roster { keys, nodes };
        let sites = roster.sites();
        if sites.is_empty() {
            return Ok(roster);
        }
        if let Some(n) = roster.nodes.iter().find(|n| n.site.is_none()) {
            anyhow::bail!(
                "{n} names no site, but others do: in a mesh write every node as ROLE:ID@SITE"
            );
        }
        if let Some(n) = roster.nodes.iter().find(|n| sites.contains(&n.id.as_str())) {
            anyhow::bail!(
                "{n}: a site may not be named like a node (a site's name is its router's username)"
            );
        }
        let hubs: Vec<&str> = roster
            .nodes
            .iter()
            .filter(|n| n.role == NodeRole::Learner)
            .filter_map(|n| n.site.as_deref())
            .collect();
        anyhow::ensure!(
            !hubs.is_empty(),
            "a mesh needs a learner: its site is the hub the other sites' routers dial"
        );
        anyhow::ensure!(
            hubs.iter().all(|h| *h == hubs[0]),
            "the learners stand at sites {hubs:?}: they must share one site, the hub"
        );
        Ok(roster)
    }

    /// The sites of a mesh, in roster order (empty without sites).
    pub fn sites(&self) -> Vec<&str> {
        let mut sites: Vec<&str> = Vec::new();
        for site in self.nodes.iter().filter_map(|n| n.site.as_deref()) {
            if !sites.contains(&site) {
                sites.push(site);
            }
        }
        sites
    }

    /// The hub of a mesh: the learner's site.
    pub fn hub(&self) -> Option<&str> {
        self.nodes
            .iter()
            .find(|n| n.role == NodeRole::Learner)
            .and_then(|n| n.site.as_deref())
    }

    /// The roster the shipped configs are written for: fleet `lab`, learner `learner`, sim
    /// workers `w0` and `w1`, robot `pi`, motion capture `mocap`, operator `operator` and
    /// watcher `watcher`.
    pub fn example() -> Roster {
        Roster::shipped(&[
            "learner:learner",
            "sim:w0",
            "sim:w1",
            "robot:pi",
            "pose:mocap",
            "operator:operator",
            "watcher:watcher",
        ])
    }

    /// The two-site roster the shipped mesh configs are written for: fleet `lab`; at
    /// `site-a` (the hub) learner `learner`, sim worker `a0`, robot `pi`, motion capture
    /// `mocap` and operator `operator`; at `site-b` sim workers `b0` and `b1` and watcher
    /// `watcher`.
    pub fn mesh_example() -> Roster {
        Roster::shipped(&[
            "learner:learner@site-a",
            "sim:a0@site-a",
            "robot:pi@site-a",
            "pose:mocap@site-a",
            "operator:operator@site-a",
            "sim:b0@site-b",
            "sim:b1@site-b",
            "watcher:watcher@site-b",
        ])
    }

    /// A roster of fleet `lab` the shipped configs are written for (valid by construction).
    fn shipped(nodes: &[&str]) -> Roster {
        let nodes = nodes
            .iter()
            .map(|n| n.parse().expect("a valid node"))
            .collect();
        Roster::new("lab", nodes).expect("a valid roster")
    }

    /// The command line that writes the config of this roster's router (of `site`, in a
    /// mesh).
    pub fn command_line(&self, link: Link, site: Option<&str>) -> String {
        let mut line = format!("snakectl acl --fleet {}", self.keys.fleet());
        for n in &self.nodes {
            line += &format!(" --node {n}");
        }
        line += &format!(" --link {}", link.scheme());
        if let Some(site) = site {
            line += &format!(" --site {site}");
        }
        line
    }

    /// The whole config of the router (of `site`, in a mesh) as JSON5 text: listening on
    /// `listen`, user/password from `USERS_FILE` and, for TLS, the certificate placeholders
    /// `CA_FILE`, `ROUTER_CERT_FILE` and `ROUTER_KEY_FILE`; a site other than the hub also
    /// dials `HUB_ROUTER_HOST` as user `<site>` with `ROUTER_PASSWORD` (replace them all;
    /// see deploy/README.md).
    pub fn router_config(
        &self,
        link: Link,
        listen: &str,
        site: Option<&str>,
    ) -> anyhow::Result<String> {
        let sites = self.sites();
        match site {
            None => anyhow::ensure!(
                sites.is_empty(),
                "the roster names sites {sites:?}: say which site's router to write (--site)"
            ),
            Some(site) => {
                anyhow::ensure!(
                    sites.contains(&site),
                    "site {site:?} is not in the roster (its sites: {sites:?})"
                );
                anyhow::ensure!(
                    link == Link::Tls,
                    "a mesh of routers needs --link tls: a site's router knows the hub's \
                     router only by its certificate"
                );
            }
        }
        let hub = self.hub();
        let spoke = site.is_some() && site != hub;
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
        let mut config = json!({
            "mode": "router",
            "listen": { "endpoints": [listen] },
            "scouting": { "multicast": { "enabled": false }, "gossip": { "enabled": false } },
            "transport": transport,
            "access_control": self.access_control(link, site)?,
        });
        if let (true, Some(site)) = (spoke, site) {
            let to_hub = format!("{}/HUB_ROUTER_HOST:7447", link.scheme());
            // Dial the hub for ever, whichever of the two starts first.
            config["connect"] =
                json!({ "endpoints": [to_hub], "timeout_ms": -1, "exit_on_failure": false });
            let auth = &mut config["transport"]["auth"]["usrpwd"];
            auth["user"] = json!(site);
            auth["password"] = json!("ROUTER_PASSWORD");
            let tls = &mut config["transport"]["link"]["tls"];
            tls["connect_certificate"] = json!("ROUTER_CERT_FILE");
            tls["connect_private_key"] = json!("ROUTER_KEY_FILE");
        }
        let nodes: Vec<String> = self.nodes.iter().map(Node::to_string).collect();
        let mut placeholders = match link {
            Link::Tcp => {
                "// Replace USERS_FILE with the `user:password` file (mode 600).\n".to_owned()
            }
            Link::Tls => {
                "// Replace USERS_FILE with the `user:password` file (mode 600), CA_FILE with the\n\
                 // lab CA's certificate, ROUTER_CERT_FILE and ROUTER_KEY_FILE with this router's\n\
                 // certificate (the router host in its subjectAltName) and key (mode 600).\n"
                    .to_owned()
            }
        };
        match (site, hub) {
            (Some(site), Some(hub)) if spoke => {
                placeholders += &format!(
                    "// Site {site:?} of a mesh around hub {hub:?}: this router dials the hub's.\n\
                     // Its certificate has common name {site:?} and serves as server and client\n\
                     // certificate; replace HUB_ROUTER_HOST with the hub router's host (in its\n\
                     // certificate, whose common name is {hub:?}) and ROUTER_PASSWORD with this\n\
                     // router's password in the hub's USERS_FILE.\n"
                );
            }
            (Some(site), _) => {
                placeholders += &format!(
                    "// Site {site:?}, the hub of a mesh: the other sites' routers dial this one,\n\
                     // each with a `<site>:password` line in USERS_FILE and a certificate whose\n\
                     // common name is its site. This router's certificate has common name {site:?}.\n"
                );
            }
            _ => {}
        }
        let mut text = format!(
            "// The Zenoh router of fleet {fleet:?}, written by\n//   {line}\n\
             // Nodes (each its own user: its id): {nodes}.\n{placeholders}\
             // Every node is a client of its router. What each role may do: deploy/src/acl/.\n",
            fleet = self.keys.fleet(),
            line = self.command_line(link, site),
            nodes = nodes.join(", "),
        );
        text += &serde_json::to_string_pretty(&config)?;
        text.push('\n');
        Ok(text)
    }
}

#[cfg(test)]
mod tests;
