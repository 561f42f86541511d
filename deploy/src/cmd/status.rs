//! `snakectl status`: the live nodes of a fleet, from their liveliness tokens.

use keyexprs::runtime::ZenohArgs;
use keyexprs::{FleetKeys, Role};
use std::time::Duration;

/// Options of `snakectl status`.
#[derive(Debug, Clone, clap::Args)]
pub struct StatusArgs {
    #[command(flatten)]
    zenoh: ZenohArgs,
    /// How long to collect answers (ms).
    #[arg(long, default_value_t = 1000)]
    timeout_ms: u64,
}

/// Queries `alive/**` and returns the live `(role, id)` pairs, sorted.
async fn live_nodes(
    session: &zenoh::Session,
    keys: &FleetKeys,
    timeout: Duration,
) -> anyhow::Result<Vec<(Role, String)>> {
    let replies = session
        .liveliness()
        .get(keys.all_alive())
        .timeout(timeout)
        .await
        .map_err(anyhow::Error::from_boxed)?;
    let mut out = Vec::new();
    while let Ok(reply) = replies.recv_async().await {
        if let Ok(sample) = reply.result() {
            if let Some((role, id)) = FleetKeys::role_and_id(sample.key_expr().as_str()) {
                out.push((role, id.to_owned()));
            }
        }
    }
    out.sort_by(|a, b| (a.0.as_str(), &a.1).cmp(&(b.0.as_str(), &b.1)));
    out.dedup();
    Ok(out)
}

/// Prints the live nodes, one `role id` per line.
pub(super) async fn run(args: &StatusArgs) -> anyhow::Result<()> {
    let timeout = Duration::from_millis(args.timeout_ms);
    let args = &args.zenoh;
    let keys = FleetKeys::new(&args.fleet)?;
    let session = args.open().await.map_err(anyhow::Error::from_boxed)?;
    // Give the session a moment to reach the peers before asking.
    tokio::time::sleep(Duration::from_millis(300)).await;
    let nodes = live_nodes(&session, &keys, timeout).await?;
    println!("fleet {}: {} live node(s)", keys.fleet(), nodes.len());
    for (role, id) in nodes {
        println!("{:<8} {id}", role.as_str());
    }
    session.close().await.map_err(anyhow::Error::from_boxed)
}
