//! `snakectl watch policy`: prints each policy version as it arrives (the latest one first,
//! from `policy/latest`, then every publication on `policy`), with its age: how long after
//! the learner issued it it arrived (both clocks the wall clock, so across hosts it is only
//! as good as their clock sync).

use keyexprs::runtime::ZenohArgs;
use keyexprs::{decode, FleetKeys, Policy};
use std::time::Duration;
use tokio::sync::mpsc;

/// What `snakectl watch` watches.
#[derive(Debug, Clone, clap::Subcommand)]
pub enum WatchArgs {
    /// Print each policy version as it arrives.
    Policy {
        #[command(flatten)]
        zenoh: ZenohArgs,
        /// Exit after this many versions.
        #[arg(long)]
        count: Option<u64>,
        /// One JSON object per line.
        #[arg(long)]
        json: bool,
    },
}

/// One line about a policy that arrived `age_ms` after the learner issued it:
/// human-readable, or its JSON view without the per-state vectors.
fn describe(p: &Policy, age_ms: u64, json: bool) -> String {
    if json {
        serde_json::json!({
            "version": p.version,
            "issued_at_unix_ms": p.issued_at_unix_ms,
            "age_ms": age_ms,
            "agent": p.agent,
            "known_fraction": p.known_fraction(),
            "n_types": p.n_types,
            "sim_transitions": p.sim_transitions,
            "real_transitions": p.real_transitions,
        })
        .to_string()
    } else {
        format!(
            "policy v{:<6} {:<16} known {:5.1}%  types {}  sim {}  real {}  age {} ms",
            p.version,
            p.agent,
            100.0 * p.known_fraction(),
            p.n_types,
            p.sim_transitions,
            p.real_transitions,
            age_ms
        )
    }
}

/// Prints policies until `count` were printed (if given) or SIGINT/SIGTERM.
pub(super) async fn run(what: &WatchArgs) -> anyhow::Result<()> {
    let WatchArgs::Policy {
        zenoh: args,
        count,
        json,
    } = what;
    let (count, json) = (*count, *json);
    let keys = FleetKeys::new(&args.fleet)?;
    let session = args.open().await.map_err(anyhow::Error::from_boxed)?;
    let (tx, mut rx) = mpsc::unbounded_channel::<Vec<u8>>();
    let sub_tx = tx.clone();
    let _sub = session
        .declare_subscriber(keys.policy())
        .callback(move |s| {
            let _ = sub_tx.send(s.payload().to_bytes().into_owned());
        })
        .await
        .map_err(anyhow::Error::from_boxed)?;
    let replies = session
        .get(keys.policy_latest())
        .timeout(Duration::from_secs(2))
        .await
        .map_err(anyhow::Error::from_boxed)?;
    tokio::spawn(async move {
        while let Ok(reply) = replies.recv_async().await {
            if let Ok(s) = reply.result() {
                let _ = tx.send(s.payload().to_bytes().into_owned());
            }
        }
    });
    let stop = keyexprs::runtime::wait_for_stop(None);
    tokio::pin!(stop);
    let (mut printed, mut newest) = (0u64, 0u64);
    while count.is_none_or(|c| printed < c) {
        let bytes = tokio::select! {
            b = rx.recv() => match b { Some(b) => b, None => break },
            _ = &mut stop => break,
        };
        match decode::<Policy>(&bytes) {
            Ok(p) if p.version > newest => {
                let age_ms = keyexprs::unix_ms().saturating_sub(p.issued_at_unix_ms);
                newest = p.version;
                printed += 1;
                println!("{}", describe(&p, age_ms, json));
            }
            Ok(_) => {}
            Err(e) => tracing::warn!("undecodable policy: {e}"),
        }
    }
    session.close().await.map_err(anyhow::Error::from_boxed)
}
