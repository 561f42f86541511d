//! Every key expression of the snake-rl fleet, built in one place (the user-facing contract):
//!
//! ```text
//! snake/<fleet>/v1/transitions/<sim|real>/<worker_id>   TransitionBatch (postcard)
//! snake/<fleet>/v1/policy                               Policy (postcard), each new version
//! snake/<fleet>/v1/policy/latest                        queryable: postcard, or JSON for ?format=json
//! snake/<fleet>/v1/stats/<role>/<id>                    stats (JSON)
//! snake/<fleet>/v1/alive/<role>/<id>                    liveliness tokens
//! snake/<fleet>/v1/ack/<worker_id>                      Ack (postcard)
//! snake/<fleet>/v1/cmd/estop/<operator>                 EStop (JSON): engage or release
//! snake/<fleet>/v1/pose/<robot>                         PoseMsg (JSON), from localisation
//! ```

use serde::{Deserialize, Serialize};
use std::fmt;
use thiserror::Error;

/// The key prefix of every fleet.
pub const ROOT: &str = "snake";
/// The version segment of the key space (bumped only with an incompatible key layout).
pub const KEY_VERSION: &str = "v1";
/// The selector parameter that asks `policy/latest` for JSON: `?format=json`.
pub const FORMAT_PARAM: &str = "format";
/// The value of [`FORMAT_PARAM`] that selects JSON.
pub const FORMAT_JSON: &str = "json";

/// A name that fails the key-segment rules.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("{what} {name:?} is not a valid key segment: use 1-64 characters from [A-Za-z0-9_.-]")]
pub struct BadName {
    /// Which kind of name (fleet, worker id ...).
    pub what: &'static str,
    /// The rejected name.
    pub name: String,
}

/// Checks that `name` can stand as one key segment: 1 to 64 characters of `[A-Za-z0-9_.-]`
/// (no `/`, no wildcard, no `$`, `?` or `#`).
pub fn check_segment(what: &'static str, name: &str) -> Result<(), BadName> {
    let ok = !name.is_empty()
        && name.len() <= 64
        && name
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || matches!(b, b'_' | b'-' | b'.'));
    if ok {
        Ok(())
    } else {
        Err(BadName {
            what,
            name: name.to_owned(),
        })
    }
}

/// Where transitions come from: the simulator or the real robot (kept in separate counts).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Source {
    /// A sim worker.
    Sim,
    /// The robot bridge.
    Real,
}

impl Source {
    /// The key segment: `sim` or `real`.
    pub fn as_str(self) -> &'static str {
        match self {
            Source::Sim => "sim",
            Source::Real => "real",
        }
    }
}

/// The role of a node, as it appears in `stats/<role>/<id>` and `alive/<role>/<id>`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Role {
    /// The learner.
    Learner,
    /// A sim worker.
    Sim,
    /// The robot bridge.
    Robot,
    /// A watcher (snakectl, dashboards).
    Watcher,
}

impl Role {
    /// All roles, in key order.
    pub const ALL: [Role; 4] = [Role::Learner, Role::Sim, Role::Robot, Role::Watcher];

    /// The key segment.
    pub fn as_str(self) -> &'static str {
        match self {
            Role::Learner => "learner",
            Role::Sim => "sim",
            Role::Robot => "robot",
            Role::Watcher => "watcher",
        }
    }

    /// Parses a key segment.
    pub fn parse(s: &str) -> Option<Role> {
        Role::ALL.into_iter().find(|r| r.as_str() == s)
    }
}

impl fmt::Display for Role {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// The key expressions of one fleet. Built once from a checked fleet name.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FleetKeys {
    fleet: String,
    base: String,
}

impl FleetKeys {
    /// The keys of fleet `fleet` (checked by [`check_segment`]).
    pub fn new(fleet: &str) -> Result<Self, BadName> {
        check_segment("fleet", fleet)?;
        Ok(FleetKeys {
            fleet: fleet.to_owned(),
            base: format!("{ROOT}/{fleet}/{KEY_VERSION}"),
        })
    }

    /// The fleet name.
    pub fn fleet(&self) -> &str {
        &self.fleet
    }

    /// `snake/<fleet>/v1/transitions/<source>/<worker_id>`.
    pub fn transitions(&self, source: Source, worker_id: &str) -> Result<String, BadName> {
        check_segment("worker id", worker_id)?;
        Ok(format!(
            "{}/transitions/{}/{worker_id}",
            self.base,
            source.as_str()
        ))
    }

    /// `snake/<fleet>/v1/transitions/**`: every worker's batches.
    pub fn all_transitions(&self) -> String {
        format!("{}/transitions/**", self.base)
    }

    /// `snake/<fleet>/v1/policy`.
    pub fn policy(&self) -> String {
        format!("{}/policy", self.base)
    }

    /// `snake/<fleet>/v1/policy/latest` (queryable).
    pub fn policy_latest(&self) -> String {
        format!("{}/policy/latest", self.base)
    }

    /// `snake/<fleet>/v1/policy/latest?format=json`.
    pub fn policy_latest_json(&self) -> String {
        format!("{}/policy/latest?{FORMAT_PARAM}={FORMAT_JSON}", self.base)
    }

    /// `snake/<fleet>/v1/stats/<role>/<id>`.
    pub fn stats(&self, role: Role, id: &str) -> Result<String, BadName> {
        check_segment("node id", id)?;
        Ok(format!("{}/stats/{role}/{id}", self.base))
    }

    /// `snake/<fleet>/v1/stats/**`.
    pub fn all_stats(&self) -> String {
        format!("{}/stats/**", self.base)
    }

    /// `snake/<fleet>/v1/alive/<role>/<id>`.
    pub fn alive(&self, role: Role, id: &str) -> Result<String, BadName> {
        check_segment("node id", id)?;
        Ok(format!("{}/alive/{role}/{id}", self.base))
    }

    /// `snake/<fleet>/v1/alive/<role>/*`: every live node of one role.
    pub fn alive_role(&self, role: Role) -> String {
        format!("{}/alive/{role}/*", self.base)
    }

    /// `snake/<fleet>/v1/alive/**`.
    pub fn all_alive(&self) -> String {
        format!("{}/alive/**", self.base)
    }

    /// `snake/<fleet>/v1/ack/<worker_id>`.
    pub fn ack(&self, worker_id: &str) -> Result<String, BadName> {
        check_segment("worker id", worker_id)?;
        Ok(format!("{}/ack/{worker_id}", self.base))
    }

    /// `snake/<fleet>/v1/ack/**`.
    pub fn all_acks(&self) -> String {
        format!("{}/ack/**", self.base)
    }

    /// The sender a transitions key names: `(fleet, source, worker id)` of
    /// `snake/<fleet>/v1/transitions/<sim|real>/<worker_id>`, each segment checked by
    /// [`check_segment`]; `None` for any other key.
    pub fn transitions_sender(key: &str) -> Option<(&str, Source, &str)> {
        let mut parts = key.split('/');
        let (root, fleet, version, kind) =
            (parts.next()?, parts.next()?, parts.next()?, parts.next()?);
        let (source, worker_id) = (parts.next()?, parts.next()?);
        let source = [Source::Sim, Source::Real]
            .into_iter()
            .find(|s| s.as_str() == source)?;
        let well_formed = root == ROOT
            && version == KEY_VERSION
            && kind == "transitions"
            && parts.next().is_none()
            && check_segment("fleet", fleet).is_ok()
            && check_segment("worker id", worker_id).is_ok();
        well_formed.then_some((fleet, source, worker_id))
    }

    /// Splits `.../<role>/<id>` at the end of a stats or liveliness key.
    pub fn role_and_id(key: &str) -> Option<(Role, &str)> {
        let mut parts = key.rsplitn(3, '/');
        let id = parts.next()?;
        let role = Role::parse(parts.next()?)?;
        Some((role, id))
    }
}

/// The robot's keys.
impl FleetKeys {
    /// `snake/<fleet>/v1/cmd/estop/<operator>`: the key names who sends the e-stop (the ACL
    /// lets each operator put only on its own).
    pub fn estop(&self, operator: &str) -> Result<String, BadName> {
        check_segment("operator id", operator)?;
        Ok(format!("{}/cmd/estop/{operator}", self.base))
    }

    /// `snake/<fleet>/v1/cmd/estop/*`: every operator's e-stop.
    pub fn all_estops(&self) -> String {
        format!("{}/cmd/estop/*", self.base)
    }

    /// The operator an e-stop key `snake/<fleet>/v1/cmd/estop/<operator>` names.
    pub fn estop_sender(key: &str) -> Option<&str> {
        let mut parts = key.split('/');
        let (root, fleet, version) = (parts.next()?, parts.next()?, parts.next()?);
        let (cmd, estop, operator) = (parts.next()?, parts.next()?, parts.next()?);
        let well_formed = root == ROOT
            && version == KEY_VERSION
            && (cmd, estop) == ("cmd", "estop")
            && parts.next().is_none()
            && check_segment("fleet", fleet).is_ok()
            && check_segment("operator id", operator).is_ok();
        well_formed.then_some(operator)
    }

    /// `snake/<fleet>/v1/pose/*`: every robot's pose.
    pub fn all_poses(&self) -> String {
        format!("{}/pose/*", self.base)
    }

    /// `snake/<fleet>/v1/**`: every key of the fleet.
    pub fn all(&self) -> String {
        format!("{}/**", self.base)
    }

    /// `snake/<fleet>/v1/pose/<robot>`.
    pub fn pose(&self, robot: &str) -> Result<String, BadName> {
        check_segment("robot id", robot)?;
        Ok(format!(
            "{ROOT}/{}/{KEY_VERSION}/pose/{robot}",
            self.fleet()
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_follow_the_contract() {
        let k = FleetKeys::new("lab-1").unwrap();
        let built = [
            k.transitions(Source::Sim, "w0").unwrap(),
            k.transitions(Source::Real, "pi").unwrap(),
            k.policy(),
            k.policy_latest(),
            k.policy_latest_json(),
            k.stats(Role::Learner, "l").unwrap(),
            k.alive(Role::Watcher, "x").unwrap(),
            k.ack("w0").unwrap(),
        ];
        let expected = [
            "transitions/sim/w0",
            "transitions/real/pi",
            "policy",
            "policy/latest",
            "policy/latest?format=json",
            "stats/learner/l",
            "alive/watcher/x",
            "ack/w0",
        ];
        for (key, tail) in built.iter().zip(expected) {
            assert_eq!(key, &format!("snake/lab-1/v1/{tail}"));
        }
        assert_eq!(
            FleetKeys::role_and_id("snake/lab-1/v1/alive/sim/w3"),
            Some((Role::Sim, "w3"))
        );
        assert_eq!(
            FleetKeys::transitions_sender(&built[1]),
            Some(("lab-1", Source::Real, "pi"))
        );
    }

    #[test]
    fn only_a_transitions_key_names_a_sender() {
        for bad in [
            "snake/lab/v1/transitions/sim",
            "snake/lab/v1/transitions/sim/w0/extra",
            "snake/lab/v1/transitions/robot/w0",
            "snake/lab/v2/transitions/sim/w0",
            "snake/lab/v1/ack/sim/w0",
            "snakes/lab/v1/transitions/sim/w0",
            "snake/lab/v1/transitions/sim/*",
            "snake/*/v1/transitions/sim/w0",
        ] {
            assert_eq!(FleetKeys::transitions_sender(bad), None, "{bad}");
        }
    }

    #[test]
    fn bad_names_are_refused() {
        for bad in ["", "a/b", "*", "a**", "x$y", "q?", "h#", &"z".repeat(65)] {
            assert!(FleetKeys::new(bad).is_err(), "{bad:?}");
        }
        let k = FleetKeys::new("f").unwrap();
        assert!(k.transitions(Source::Sim, "w/1").is_err());
        assert!(k.ack("**").is_err());
    }
}
