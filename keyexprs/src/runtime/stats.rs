//! Publishing a node's stats: JSON on its `stats/<role>/<id>` key, readable from any language.

use crate::{to_json, STATS_ENCODING};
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
