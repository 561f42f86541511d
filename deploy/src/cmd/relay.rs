//! `snakectl relay`: a TCP relay that stands in for a long or flaky link (delay, jitter,
//! stalls; [`crate::relay`]), run as its own process, for example inside a test host's
//! network namespace ([`crate::lab`]). Runs until SIGINT or SIGTERM.

use crate::relay::{LinkShape, Relay};
use keyexprs::runtime::wait_for_stop;
use std::net::SocketAddr;
use std::time::Duration;

/// Options of `snakectl relay`.
#[derive(Debug, Clone, clap::Args)]
pub struct RelayArgs {
    /// The address to listen on, e.g. `198.18.0.1:7448`.
    #[arg(long)]
    pub listen: SocketAddr,
    /// The address to forward to, e.g. `198.18.0.1:7447` (a router).
    #[arg(long)]
    pub to: SocketAddr,
    /// One-way delay, ms (each direction).
    #[arg(long, default_value_t = 0)]
    pub delay_ms: u64,
    /// The delay varies uniformly by up to this much either way, ms (at most the delay).
    #[arg(long, default_value_t = 0)]
    pub jitter_ms: u64,
    /// A stall (nothing delivered, connections kept) begins every this many ms (0: never).
    #[arg(long, default_value_t = 0)]
    pub stall_every_ms: u64,
    /// Each stall lasts this many ms.
    #[arg(long, default_value_t = 0)]
    pub stall_ms: u64,
    /// Seed of the jitter.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

/// Relays until stopped.
pub(super) async fn run(args: &RelayArgs) -> anyhow::Result<()> {
    let ms = Duration::from_millis;
    let shape = LinkShape {
        delay: ms(args.delay_ms),
        jitter: ms(args.jitter_ms),
        stall_every: ms(args.stall_every_ms),
        stall_for: ms(args.stall_ms),
    };
    shape.check()?;
    let relay = Relay::shaped(args.listen, args.to, shape, args.seed).await?;
    tracing::info!(listen = %relay.listen, to = %args.to, ?shape, "relaying");
    tokio::select! {
        _ = relay.serve() => anyhow::bail!("the relay's listener failed"),
        _ = wait_for_stop(None) => Ok(()),
    }
}
