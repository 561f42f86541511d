//! The learner child both learner phases run: this binary re-run as `learner`, a peer that
//! listens on a free loopback port and timestamps its puts (Zenoh HLC, for the policy
//! latency), with the bench's ack and stats cadences.

use crate::{FLEET, LEARNER_ID};
use anyhow::Context;
use keyexprs::runtime::{free_port, ChildProc, ZenohArgs};
use std::path::Path;

/// A learner child and the endpoint it listens on.
pub struct LearnerChild {
    pub proc: ChildProc,
    pub endpoint: String,
}

/// Spawns the learner child, its files in `dir`, stopping itself after `backstop_s`,
/// acknowledging every `ack_interval_ms`, with `extra` arguments (`--ephemeral` for the
/// phases that measure ingestion alone).
pub fn spawn_learner(
    dir: &Path,
    backstop_s: f64,
    ack_interval_ms: u64,
    extra: &[&str],
) -> anyhow::Result<LearnerChild> {
    let endpoint = format!("tcp/127.0.0.1:{}", free_port()?);
    let config = dir.join("learner-zenoh.json5");
    std::fs::write(
        &config,
        "{ mode: \"peer\", scouting: { multicast: { enabled: false } }, \
         timestamping: { enabled: true } }",
    )?;
    let zenoh = ZenohArgs {
        fleet: FLEET.to_owned(),
        listen: vec![endpoint.clone()],
        zenoh_config: Some(config),
        ..ZenohArgs::default()
    };
    let mut args = vec!["learner".to_owned()];
    args.extend(zenoh.to_cli());
    args.extend(
        [
            "--id",
            LEARNER_ID,
            "--ack-interval-ms",
            &ack_interval_ms.to_string(),
            "--stats-interval-ms",
            "250",
            "--duration",
            &backstop_s.to_string(),
        ]
        .map(str::to_owned),
    );
    args.extend(extra.iter().map(|s| s.to_string()));
    let exe = std::env::current_exe().context("locating this binary")?;
    let proc = ChildProc::spawn(LEARNER_ID, &exe, &args, dir)?;
    Ok(LearnerChild { proc, endpoint })
}
