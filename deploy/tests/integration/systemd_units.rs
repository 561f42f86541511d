//! The shipped systemd units (`deploy/systemd/*.service`, `deploy/pi/robot-bridge.service`)
//! run what the code accepts: each unit's `ExecStart=` (specifiers filled in as systemd
//! would for instance 0 of host `hosta`) parses with the real command line, each runs under
//! a user of its own with a state directory and `Restart=always`, and the learner keeps its
//! state in its unit's state directory.

use clap::Parser;
use deploy::cmd::Cli;
use std::collections::BTreeSet;
use std::path::Path;

/// The shipped units, by path in `deploy/`.
const UNITS: [&str; 4] = [
    "systemd/snake-router.service",
    "systemd/snake-learner.service",
    "systemd/snake-sim-worker@.service",
    "pi/robot-bridge.service",
];

/// The value of the first `key=` line of `unit`.
fn value<'a>(unit: &'a str, key: &str) -> Option<&'a str> {
    unit.lines()
        .find_map(|l| l.strip_prefix(key)?.strip_prefix('='))
        .map(str::trim)
}

/// `ExecStart=` as `snakectl` arguments: each node binary is also a snakectl subcommand
/// that takes the same options.
fn as_snakectl(exec: &str) -> Vec<String> {
    let filled = exec
        .replace("${SEED_BASE}", "1")
        .replace("%i", "0")
        .replace("%l", "hosta");
    let mut words = filled.split_whitespace().map(str::to_owned);
    let program = words.next().unwrap();
    let name = Path::new(&program).file_name().unwrap().to_str().unwrap();
    let mut args = vec!["snakectl".to_owned()];
    if name != "snakectl" {
        args.push(name.to_owned());
    }
    args.extend(words);
    args
}

#[test]
fn every_unit_runs_a_command_line_the_code_accepts_under_its_own_user() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut users = BTreeSet::new();
    for name in UNITS {
        let unit = std::fs::read_to_string(dir.join(name)).unwrap();
        let exec = value(&unit, "ExecStart").unwrap_or_else(|| panic!("{name}: no ExecStart"));
        let args = as_snakectl(exec);
        if let Err(e) = Cli::try_parse_from(&args) {
            panic!("{name}: `{}` does not parse: {e}", args.join(" "));
        }
        assert_eq!(value(&unit, "Restart"), Some("always"), "{name}");
        assert!(value(&unit, "StateDirectory").is_some(), "{name}");
        let user = value(&unit, "User").unwrap_or_else(|| panic!("{name}: no User"));
        assert!(
            users.insert(user.to_owned()),
            "{name}: user {user} is shared"
        );
        assert!(
            args.iter().any(|a| a == "--zenoh-config" || a == "--vent"),
            "{name}: no Zenoh config"
        );
    }
    let learner = std::fs::read_to_string(dir.join(UNITS[1])).unwrap();
    let state = value(&learner, "StateDirectory").unwrap();
    assert!(
        value(&learner, "ExecStart")
            .unwrap()
            .contains(&format!("--state-dir /var/lib/{state}")),
        "the learner's state is not in its unit's state directory"
    );
}
