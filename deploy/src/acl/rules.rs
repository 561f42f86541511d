//! The `access_control` section of one router's config: who its subjects are, and the
//! rules each may use.
//!
//! A subject is a node attached to this router, or, in a mesh, another site's router,
//! which speaks for the nodes behind it. A router's rules are the union of those nodes'
//! rules (it puts what they put, reads what they read), so a site's router can speak only
//! for its own site's nodes, and each node is held to its own keys by its own router.

use super::{Link, Node, NodeRole, Roster};
use keyexprs::{Role, Source};
use serde_json::{json, Value};

/// Who a router grants rules to, and for whom.
struct Subject<'a> {
    /// The subject's id: a node id, or another site's name.
    id: &'a str,
    /// Its Zenoh username, if it authenticates with one (a hub's router does not: it is
    /// dialled, and shows only its certificate).
    username: Option<&'a str>,
    /// The nodes it speaks for: the node itself, or every node behind a router.
    members: Vec<&'a Node>,
}

impl Roster {
    /// The `access_control` section of the router of `site` (`None`: the one router of a
    /// roster without sites).
    pub(super) fn access_control(&self, link: Link, site: Option<&str>) -> anyhow::Result<Value> {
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
        // Each node's own rules, made once: a subject names those of its members.
        let mut own: Vec<(&str, Vec<Value>)> = Vec::new();
        for n in &self.nodes {
            let names = self.node_rules(n)?;
            own.push((&n.id, names.iter().map(|r| r["id"].clone()).collect()));
            rules.extend(names);
        }
        let (mut subjects, mut policies) = (Vec::new(), Vec::new());
        for s in self.subjects(site) {
            let mut names: Vec<Value> = vec![json!("see_declarations")];
            if s.members.iter().any(|n| n.role != NodeRole::Pose) {
                names.push(json!("ask_liveliness"));
            }
            if s.members.iter().all(|n| n.role != NodeRole::Robot) {
                names.push(json!("estop_is_for_robots"));
            }
            for n in &s.members {
                let (_, ids) = own
                    .iter()
                    .find(|(id, _)| *id == n.id)
                    .expect("a roster node");
                names.extend(ids.iter().cloned());
            }
            let mut subject = json!({ "id": s.id });
            if let Some(user) = s.username {
                subject["usernames"] = json!([user]);
            }
            if link == Link::Tls {
                subject["cert_common_names"] = json!([s.id]);
            }
            subjects.push(subject);
            policies.push(json!({ "id": s.id, "subjects": [s.id], "rules": names }));
        }
        Ok(json!({
            "enabled": true,
            "default_permission": "deny",
            "rules": rules,
            "subjects": subjects,
            "policies": policies,
        }))
    }

    /// The subjects of the router of `site`: its own nodes, each for itself; at the hub, the
    /// router of every other site for that site's nodes; at another site, the hub's router
    /// for every node that is not at this site (the mesh is a star around the hub).
    fn subjects(&self, site: Option<&str>) -> Vec<Subject<'_>> {
        let mut out: Vec<Subject<'_>> = self
            .nodes
            .iter()
            .filter(|n| n.site.as_deref() == site)
            .map(|n| Subject {
                id: &n.id,
                username: Some(&n.id),
                members: vec![n],
            })
            .collect();
        let (Some(site), Some(hub)) = (site, self.hub()) else {
            return out;
        };
        let behind = |other: &dyn Fn(&str) -> bool| -> Vec<&Node> {
            self.nodes
                .iter()
                .filter(|n| n.site.as_deref().is_some_and(other))
                .collect()
        };
        if site == hub {
            for other in self.sites().into_iter().filter(|s| *s != hub) {
                out.push(Subject {
                    id: other,
                    username: Some(other),
                    members: behind(&|s| s == other),
                });
            }
        } else {
            out.push(Subject {
                id: hub,
                username: None,
                members: behind(&|s| s != site),
            });
        }
        out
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
