//! Asking a learner for its current policy: the `policy/latest` query that a late joiner
//! (sim worker, robot bridge) or a tool (`snakectl render`) sends once, instead of waiting
//! for the next publication.

use crate::decode;
use crate::FleetKeys;
use crate::Policy;
use std::time::Duration;
use zenoh::Session;

/// Queries `policy/latest` and hands every reply's payload to `offer`, for at most `timeout`.
pub async fn fetch_latest_policy(
    session: &Session,
    keys: &FleetKeys,
    timeout: Duration,
    mut offer: impl FnMut(&[u8]),
) -> zenoh::Result<()> {
    let replies = session.get(keys.policy_latest()).timeout(timeout).await?;
    while let Ok(reply) = replies.recv_async().await {
        if let Ok(sample) = reply.result() {
            offer(&sample.payload().to_bytes());
        }
    }
    Ok(())
}

/// The newest decodable policy answering `policy/latest` within `timeout` (`None`: no
/// learner answered); an undecodable reply is logged and skipped.
pub async fn newest_policy(
    session: &Session,
    keys: &FleetKeys,
    timeout: Duration,
) -> zenoh::Result<Option<Policy>> {
    let mut best: Option<Policy> = None;
    fetch_latest_policy(session, keys, timeout, |bytes| {
        match decode::<Policy>(bytes) {
            Ok(p) if best.as_ref().is_none_or(|b| p.version > b.version) => best = Some(p),
            Ok(_) => {}
            Err(e) => tracing::warn!("undecodable policy reply: {e}"),
        }
    })
    .await?;
    Ok(best)
}
