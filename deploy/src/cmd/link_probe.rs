//! `snakectl link-probe`: raw Zenoh over a link, with no learner and no protocol of ours,
//! to tell what the link itself carries. `send` puts payloads of a chosen size on a
//! transition key (blocking when the link is full, as a sender of batches does); `receive`
//! counts what arrives on every transition key of the fleet and each payload's one-way
//! delay, and prints one JSON summary line. The payload's first 8 bytes are its send time
//! (µs since the Unix epoch), so the delay is exact only when both ends share a clock (one
//! machine, or hosts synchronised far better than the delay).

use agents::experiment::percentile;
use keyexprs::runtime::{print_summary, wait_for_stop, ZenohArgs};
use keyexprs::{FleetKeys, Source};
use serde::Serialize;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};
use zenoh::qos::CongestionControl;

/// The smallest payload: the send time.
const STAMP_BYTES: usize = 8;
/// The largest payload a probe sends (Zenoh fragments above its batch size).
const MAX_PROBE_BYTES: usize = 1 << 20;

/// Options of `snakectl link-probe`.
#[derive(Debug, Clone, clap::Subcommand)]
pub enum LinkProbeArgs {
    /// Put payloads on `transitions/sim/<id>` for a while.
    Send(SendArgs),
    /// Count what arrives on `transitions/**` and its one-way delay; print a summary.
    Receive(ReceiveArgs),
}

/// Options of `snakectl link-probe send`.
#[derive(Debug, Clone, clap::Args)]
pub struct SendArgs {
    /// Zenoh: how to reach the router.
    #[command(flatten)]
    pub zenoh: ZenohArgs,
    /// The sender id (the last segment of its key).
    #[arg(long, default_value = "probe")]
    pub id: String,
    /// Bytes a payload (8 to 1 MiB).
    #[arg(long, default_value_t = 6500)]
    pub bytes: usize,
    /// Payloads a second (0: as fast as the link takes them).
    #[arg(long, default_value_t = 0.0)]
    pub rate: f64,
    /// Send for this many seconds.
    #[arg(long, default_value_t = 10.0)]
    pub seconds: f64,
}

/// Options of `snakectl link-probe receive`.
#[derive(Debug, Clone, clap::Args)]
pub struct ReceiveArgs {
    /// Zenoh: how to reach the router.
    #[command(flatten)]
    pub zenoh: ZenohArgs,
    /// Stop after this many seconds [default: at SIGINT or SIGTERM].
    #[arg(long)]
    pub seconds: Option<f64>,
}

/// What `link-probe receive` prints when it stops.
#[derive(Debug, Clone, Serialize)]
pub struct ProbeSummary {
    /// Always `summary`.
    pub event: &'static str,
    /// Payloads received.
    pub messages: u64,
    /// Their bytes.
    pub bytes: u64,
    /// Seconds from the first arrival to the last.
    pub seconds: f64,
    /// Bytes a second after the first arrival (0 with fewer than two).
    pub bytes_per_s: f64,
    /// The one-way delay's median, ms.
    pub delay_p50_ms: Option<f64>,
    /// Its 99th percentile, ms.
    pub delay_p99_ms: Option<f64>,
    /// Its minimum, ms.
    pub delay_min_ms: Option<f64>,
}

/// Runs one end of the probe.
pub(super) async fn run(args: &LinkProbeArgs) -> anyhow::Result<()> {
    match args {
        LinkProbeArgs::Send(a) => send(a).await,
        LinkProbeArgs::Receive(a) => Ok(print_summary(&receive(a).await?)?),
    }
}

/// Microseconds since the Unix epoch.
fn unix_us() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_micros() as u64)
}

async fn send(a: &SendArgs) -> anyhow::Result<()> {
    anyhow::ensure!(
        (STAMP_BYTES..=MAX_PROBE_BYTES).contains(&a.bytes),
        "--bytes {}: a payload holds {STAMP_BYTES} to {MAX_PROBE_BYTES} bytes",
        a.bytes
    );
    anyhow::ensure!(
        a.rate.is_finite() && a.rate >= 0.0 && a.seconds.is_finite() && a.seconds > 0.0,
        "--rate must be 0 or more and --seconds more than 0"
    );
    let keys = FleetKeys::new(&a.zenoh.fleet)?;
    let session = a.zenoh.open().await.map_err(anyhow::Error::from_boxed)?;
    let publisher = session
        .declare_publisher(keys.transitions(Source::Sim, &a.id)?)
        .congestion_control(CongestionControl::Block)
        .await
        .map_err(anyhow::Error::from_boxed)?;
    let mut payload = vec![0u8; a.bytes];
    let started = Instant::now();
    let mut sent = 0u64;
    while started.elapsed().as_secs_f64() < a.seconds {
        if a.rate > 0.0 {
            let due = started + Duration::from_secs_f64(sent as f64 / a.rate);
            tokio::time::sleep_until(due.into()).await;
        }
        payload[..STAMP_BYTES].copy_from_slice(&unix_us().to_le_bytes());
        publisher
            .put(payload.clone())
            .await
            .map_err(anyhow::Error::from_boxed)?;
        sent += 1;
    }
    tracing::info!(sent, "probe sent");
    session.close().await.map_err(anyhow::Error::from_boxed)?;
    Ok(())
}

async fn receive(a: &ReceiveArgs) -> anyhow::Result<ProbeSummary> {
    let keys = FleetKeys::new(&a.zenoh.fleet)?;
    let session = a.zenoh.open().await.map_err(anyhow::Error::from_boxed)?;
    let subscriber = session
        .declare_subscriber(keys.all_transitions())
        .await
        .map_err(anyhow::Error::from_boxed)?;
    let (mut messages, mut bytes, mut first_bytes) = (0u64, 0u64, 0u64);
    let (mut first, mut last) = (None::<Instant>, Instant::now());
    let mut delays_ms = Vec::new();
    let stop = wait_for_stop(a.seconds);
    tokio::pin!(stop);
    loop {
        let sample = tokio::select! {
            _ = &mut stop => break,
            s = subscriber.recv_async() => match s {
                Ok(s) => s,
                Err(_) => break,
            },
        };
        let payload = sample.payload().to_bytes();
        let now = Instant::now();
        if first.is_none() {
            first = Some(now);
            first_bytes = payload.len() as u64;
        }
        last = now;
        messages += 1;
        bytes += payload.len() as u64;
        if let Some(stamp) = payload.get(..STAMP_BYTES) {
            let sent = u64::from_le_bytes(stamp.try_into().expect("8 bytes"));
            delays_ms.push(unix_us().saturating_sub(sent) as f64 / 1e3);
        }
    }
    session.close().await.map_err(anyhow::Error::from_boxed)?;
    delays_ms.sort_by(f64::total_cmp);
    let seconds = first.map_or(0.0, |f| (last - f).as_secs_f64());
    Ok(ProbeSummary {
        event: "summary",
        messages,
        bytes,
        seconds,
        bytes_per_s: if seconds > 0.0 {
            (bytes - first_bytes) as f64 / seconds
        } else {
            0.0
        },
        delay_p50_ms: percentile(&delays_ms, 0.5),
        delay_p99_ms: percentile(&delays_ms, 0.99),
        delay_min_ms: delays_ms.first().copied(),
    })
}
