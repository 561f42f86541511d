//! `snakectl dashboard`: a live view of a fleet in the browser. It gathers what the nodes
//! publish ([`crate::dashboard`]) and serves one page, shipped in the binary (no CDN, no
//! build step), `/api/state` (JSON) and `/events` (server-sent events) on `--http`
//! (loopback by default). Once listening it prints one JSON line,
//! `{"event":"listening","url":"http://ADDR/"}` (with `--http 127.0.0.1:0`, the port the
//! system chose), and serves until SIGINT/SIGTERM.

use crate::cmd::SnakeTruth;
use crate::dashboard::{http, Dashboard};
use clap::Args;
use keyexprs::runtime::ZenohArgs;
use keyexprs::FleetKeys;
use std::future::IntoFuture;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

/// Options of `snakectl dashboard`.
#[derive(Debug, Clone, Args)]
pub struct DashboardArgs {
    /// Zenoh connection.
    #[command(flatten)]
    pub zenoh: ZenohArgs,
    /// Where to serve the page (a loopback address unless you mean to expose the fleet).
    #[arg(long, default_value = "127.0.0.1:8080")]
    pub http: SocketAddr,
    /// The snake sim config the learner runs (JSON): draw the learned type map beside its
    /// true terrain, with the robots' poses. Without it no map is drawn.
    #[arg(long, value_name = "FILE")]
    pub sim_config: Option<PathBuf>,
    /// How often the page gets a new snapshot (ms).
    #[arg(long, default_value_t = 500)]
    pub push_ms: u64,
    /// How long to wait for the learner's answer to the latest-policy query at start (ms).
    #[arg(long, default_value_t = 1000)]
    pub timeout_ms: u64,
}

/// Serves the dashboard until SIGINT/SIGTERM.
pub(super) async fn run(args: &DashboardArgs) -> anyhow::Result<()> {
    let truth = match &args.sim_config {
        Some(path) => Some(SnakeTruth::load(Some(path.as_path()))?),
        None => None,
    };
    let keys = FleetKeys::new(&args.zenoh.fleet)?;
    let listener = tokio::net::TcpListener::bind(args.http)
        .await
        .map_err(|e| anyhow::anyhow!("cannot listen on {}: {e}", args.http))?;
    let session = args.zenoh.open().await.map_err(anyhow::Error::from_boxed)?;
    let timeout = Duration::from_millis(args.timeout_ms);
    let (dash, feeds) = Dashboard::start(&session, &keys, truth, timeout).await?;
    let app = http::router(dash, Duration::from_millis(args.push_ms.max(50)));
    let addr = listener.local_addr()?;
    println!(
        "{}",
        serde_json::json!({ "event": "listening", "url": format!("http://{addr}/") })
    );
    tracing::info!("dashboard of fleet {} on http://{addr}/", keys.fleet());
    let stop = keyexprs::runtime::wait_for_stop(None);
    // Open event streams never end, so the server is dropped at the stop, not drained.
    tokio::select! {
        served = axum::serve(listener, app).into_future() => served?,
        _ = stop => {}
    }
    drop(feeds);
    session.close().await.map_err(anyhow::Error::from_boxed)
}
