//! One node id, one node: a node declares its liveliness token `alive/<role>/<id>` only
//! after asking whether another node of the fleet already holds the id. The learner keeps a
//! ledger per sender id, so a second sim worker or robot under an id already present would
//! interleave two runs' numbering in one ledger; sim workers and robots share one id space
//! (a batch's `worker_id`), so each asks both roles.
//!
//! A node that died without closing its link (a host cut off, not a process killed: the
//! kernel closes a killed process's sockets) leaves its token until the router's lease on
//! that link expires, Zenoh's default being 10 s. So a present token is waited out for
//! [`ID_CLAIM_GRACE`] before the claim is refused.

use crate::{FleetKeys, Role};
use std::time::{Duration, Instant};
use zenoh::liveliness::LivelinessToken;
use zenoh::Session;

/// How long a node waits for another holder of its id to go before it refuses to start:
/// longer than Zenoh's default link lease (10 s).
pub const ID_CLAIM_GRACE: Duration = Duration::from_secs(12);

/// How long one liveliness query waits for replies.
const QUERY_TIMEOUT: Duration = Duration::from_millis(500);

/// The roles whose ids a node of `role` must not share: the senders of transitions share
/// one id space; every other role has its own.
fn rivals(role: Role) -> &'static [Role] {
    match role {
        Role::Sim | Role::Robot => &[Role::Sim, Role::Robot],
        Role::Learner => &[Role::Learner],
        Role::Watcher => &[Role::Watcher],
    }
}

/// The keys of the tokens that now hold `id` against a node of `role`.
async fn holders(
    session: &Session,
    keys: &FleetKeys,
    role: Role,
    id: &str,
) -> anyhow::Result<Vec<String>> {
    let mut held = Vec::new();
    for &rival in rivals(role) {
        let key = keys.alive(rival, id)?;
        let replies = session
            .liveliness()
            .get(&key)
            .timeout(QUERY_TIMEOUT)
            .await
            .map_err(anyhow::Error::from_boxed)?;
        while let Ok(reply) = replies.recv_async().await {
            if let Ok(sample) = reply.result() {
                held.push(sample.key_expr().to_string());
            }
        }
    }
    Ok(held)
}

/// Declares `alive/<role>/<id>` once no other node holds `id` (see the module docs): waits
/// up to `grace` for a present holder to go, then refuses with an error that names it.
/// Keep the token for as long as the node runs.
pub async fn claim_id(
    session: &Session,
    keys: &FleetKeys,
    role: Role,
    id: &str,
    grace: Duration,
) -> anyhow::Result<LivelinessToken> {
    let started = Instant::now();
    let mut said = false;
    loop {
        let held = holders(session, keys, role, id).await?;
        if held.is_empty() {
            break;
        }
        if started.elapsed() >= grace {
            anyhow::bail!(
                "node id {id:?} is already in use in fleet {:?} ({}): give this node another \
                 id, or stop the other one",
                keys.fleet(),
                held.join(", ")
            );
        }
        if !said {
            tracing::warn!(
                id,
                held = ?held,
                "another node holds this id: waiting up to {grace:?} for it to go"
            );
            said = true;
        }
        tokio::time::sleep(Duration::from_millis(250)).await;
    }
    session
        .liveliness()
        .declare_token(keys.alive(role, id)?)
        .await
        .map_err(anyhow::Error::from_boxed)
}
