//! The stats publisher and watcher: a node's stats as JSON on its `stats/<role>/<id>` key,
//! readable from any language, and a subscriber to `stats/**` of a fleet that hands every
//! node's stats, decoded by the role in its key, to a callback.

use crate::{
    from_json, to_json, BridgeStats, FleetKeys, LearnerStats, Role, WorkerStats, STATS_ENCODING,
};
use serde::Serialize;
use zenoh::{Session, Wait};

/// Publishes `stats` as JSON ([`STATS_ENCODING`]) on `key` (a [`crate::FleetKeys::stats`]
/// key). Stats are advisory, so a failure is logged and never stops the node.
pub fn publish_stats<T: Serialize>(session: &Session, key: &str, stats: &T) {
    let json = match to_json(stats) {
        Ok(j) => j,
        Err(e) => return tracing::warn!("stats not encodable: {e}"),
    };
    if let Err(e) = session.put(key, json).encoding(STATS_ENCODING).wait() {
        tracing::warn!("publishing stats failed: {e}");
    }
}

/// One node's stats, decoded by its role.
#[derive(Debug, Clone)]
pub enum NodeStats {
    /// A learner's.
    Learner(LearnerStats),
    /// A sim worker's.
    Sim(WorkerStats),
    /// A robot bridge's.
    Robot(BridgeStats),
}

impl NodeStats {
    /// Decodes the stats JSON a node of `role` published (`None`: undecodable, or a role that
    /// publishes no stats).
    pub fn decode(role: Role, json: &[u8]) -> Option<NodeStats> {
        match role {
            Role::Learner => from_json(json).ok().map(NodeStats::Learner),
            Role::Sim => from_json(json).ok().map(NodeStats::Sim),
            Role::Robot => from_json(json).ok().map(NodeStats::Robot),
            Role::Watcher => None,
        }
    }

    /// The transitions an actor (sim worker or robot) has made.
    pub fn actor_transitions(&self) -> Option<u64> {
        match self {
            NodeStats::Learner(_) => None,
            NodeStats::Sim(w) => Some(w.transitions),
            NodeStats::Robot(b) => Some(b.worker.transitions),
        }
    }
}

/// Subscribes to the stats of every node of the fleet; `on_stats(role, id, stats)` runs on
/// every sample whose key names a node (`stats` is `None` when undecodable). The stats flow
/// while the returned subscriber lives.
pub async fn watch_stats<F>(
    session: &zenoh::Session,
    keys: &FleetKeys,
    on_stats: F,
) -> zenoh::Result<zenoh::pubsub::Subscriber<()>>
where
    F: Fn(Role, &str, Option<NodeStats>) + Send + Sync + 'static,
{
    session
        .declare_subscriber(keys.all_stats())
        .callback(move |s| {
            if let Some((role, id)) = FleetKeys::role_and_id(s.key_expr().as_str()) {
                on_stats(role, id, NodeStats::decode(role, &s.payload().to_bytes()));
            }
        })
        .await
}
