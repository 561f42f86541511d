//! The robot bridge as a test runs it: a `snakectl robot-bridge` child (virtual robot) of
//! the cluster, and its stats, the next one or the first that matches.

use super::Cluster;
use keyexprs::runtime::ChildProc;
use keyexprs::{from_json, BridgeStats, Role};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Robot `pi`'s config in the cluster's dir (stats every 100 ms, the journal and the e-stop
/// latch in `<dir>/state`), and a subscriber on its stats.
pub async fn robot_config(c: &Cluster) -> (PathBuf, Samples) {
    (robot_config_file(c), robot_stats(c).await)
}

/// Robot `pi`'s config file in the cluster's dir (see [`robot_config`]).
pub fn robot_config_file(c: &Cluster) -> PathBuf {
    let config = c.dir.join("bridge.json");
    let state = c.dir.join("state");
    let json = serde_json::json!({ "stats_interval_ms": 100, "journal": { "dir": state } });
    std::fs::write(&config, json.to_string()).unwrap();
    config
}

/// A subscriber on robot `pi`'s stats.
pub async fn robot_stats(c: &Cluster) -> Samples {
    c.session
        .declare_subscriber(c.keys.stats(Role::Robot, "pi").unwrap())
        .await
        .unwrap()
}

/// `snakectl robot-bridge --config CONFIG` as robot `pi` of the cluster.
pub fn bridge(c: &Cluster, config: &Path) -> ChildProc {
    c.spawn(
        "pi",
        &["robot-bridge"],
        &["--config", &config.display().to_string()],
    )
}

/// A subscriber on `stats/robot/<id>`.
pub type Samples =
    zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>;

/// The next robot stats within `limit`.
pub async fn next_stats(sub: &Samples, limit: Duration) -> BridgeStats {
    let sample = tokio::time::timeout(limit, sub.recv_async())
        .await
        .expect("no robot stats in time")
        .unwrap();
    from_json(&sample.payload().to_bytes()).unwrap()
}

/// Reads robot stats until one satisfies `ok` (bounded).
pub async fn wait_stats(
    sub: &Samples,
    limit: Duration,
    ok: impl Fn(&BridgeStats) -> bool,
) -> BridgeStats {
    let deadline = Instant::now() + limit;
    loop {
        let s = next_stats(sub, deadline.saturating_duration_since(Instant::now())).await;
        if ok(&s) {
            return s;
        }
    }
}
