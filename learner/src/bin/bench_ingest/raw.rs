//! Phase 3, raw Zenoh: the same workers publish the same payloads, unthrottled, to a child
//! process whose subscriber only counts messages and bytes; and that child.

use crate::workers::{
    close_workers, next_json, open_workers, start_publishing, stop_publishing, wait_alive,
    watch_after_warmup, Probe,
};
use crate::{BenchArgs, CHILD_TIMEOUT, FLEET, RAW_SINK_ID};
use anyhow::{ensure, Context};
use clap::Args;
use keyexprs::runtime::{free_port, ChildProc, ZenohArgs};
use keyexprs::{to_json, FleetKeys, Role};
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Options of the raw-Zenoh sink child.
#[derive(Args)]
pub struct RawSinkArgs {
    #[command(flatten)]
    zenoh: ZenohArgs,
    /// Publish the counts this often, ms.
    #[arg(long, default_value_t = 250)]
    stats_interval_ms: u64,
    /// Exit after this many seconds (a backstop; the bench kills it earlier).
    #[arg(long)]
    duration: f64,
}

/// What the raw sink publishes on `stats/watcher/raw-sink`.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
struct RawCounts {
    uptime_s: f64,
    messages: u64,
    bytes: u64,
}

/// The raw-Zenoh sink: counts what arrives on `transitions/**`, publishes the counts.
pub async fn raw_sink(args: RawSinkArgs) -> anyhow::Result<()> {
    let keys = FleetKeys::new(&args.zenoh.fleet)?;
    let session = args.zenoh.open().await.map_err(anyhow::Error::from_boxed)?;
    let counts = Arc::new((AtomicU64::new(0), AtomicU64::new(0)));
    let c = counts.clone();
    let _sub = session
        .declare_subscriber(keys.all_transitions())
        .callback(move |s| {
            c.0.fetch_add(1, Ordering::Relaxed);
            c.1.fetch_add(s.payload().len() as u64, Ordering::Relaxed);
        })
        .await
        .map_err(anyhow::Error::from_boxed)?;
    let _token = session
        .liveliness()
        .declare_token(keys.alive(Role::Watcher, RAW_SINK_ID)?)
        .await
        .map_err(anyhow::Error::from_boxed)?;
    let key = keys.stats(Role::Watcher, RAW_SINK_ID)?;
    let started = Instant::now();
    while started.elapsed().as_secs_f64() < args.duration {
        tokio::time::sleep(Duration::from_millis(args.stats_interval_ms.max(10))).await;
        let now = RawCounts {
            uptime_s: started.elapsed().as_secs_f64(),
            messages: counts.0.load(Ordering::Relaxed),
            bytes: counts.1.load(Ordering::Relaxed),
        };
        session
            .put(&key, to_json(&now)?)
            .await
            .map_err(anyhow::Error::from_boxed)?;
    }
    session.close().await.map_err(anyhow::Error::from_boxed)?;
    Ok(())
}

/// What the raw-Zenoh phase measured.
pub struct RawFigures {
    pub messages_per_s: f64,
    pub bytes_per_s: f64,
}

/// Phase 3: the same workers, unthrottled, to a sink that only counts.
pub async fn raw_zenoh(a: &BenchArgs, env_hash: u64, dir: &Path) -> anyhow::Result<RawFigures> {
    let keys = FleetKeys::new(FLEET)?;
    let endpoint = format!("tcp/127.0.0.1:{}", free_port()?);
    let zenoh = ZenohArgs {
        fleet: FLEET.to_owned(),
        listen: vec![endpoint.clone()],
        ..ZenohArgs::default()
    };
    let backstop = a.warmup_seconds + a.raw_seconds + 2.0 * CHILD_TIMEOUT.as_secs_f64();
    let mut args = vec!["raw-sink".to_owned()];
    args.extend(zenoh.to_cli());
    args.extend(["--duration".to_owned(), backstop.to_string()]);
    let exe = std::env::current_exe().context("locating this binary")?;
    let child = ChildProc::spawn(RAW_SINK_ID, &exe, &args, dir)?;
    let probe = Arc::new(Probe::new());
    let workers = open_workers(a.workers, &endpoint, a.batch, env_hash, &probe).await?;
    let monitor = &workers[0].session;
    wait_alive(monitor, &keys.alive(Role::Watcher, RAW_SINK_ID)?).await?;
    let threads = start_publishing(&workers, None, &probe);
    let stats_key = keys.stats(Role::Watcher, RAW_SINK_ID)?;
    let stats = watch_after_warmup(monitor, a.warmup_seconds, stats_key).await?;
    let first: RawCounts = next_json(&stats).await?;
    let mut end = first;
    while end.uptime_s - first.uptime_s < a.raw_seconds {
        end = next_json(&stats).await?;
    }
    let published = stop_publishing(&probe, threads)?;
    drop(stats);
    drop(child);
    close_workers(workers).await?;
    ensure!(published > 0, "nothing was published");
    let dt = end.uptime_s - first.uptime_s;
    Ok(RawFigures {
        messages_per_s: (end.messages - first.messages) as f64 / dt,
        bytes_per_s: (end.bytes - first.bytes) as f64 / dt,
    })
}
