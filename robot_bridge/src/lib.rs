//! # robot_bridge: the snake's onboard bridge (Raspberry Pi)
//!
//! Drives the valves at 60 Hz, reads the curvature sensors, executes the learner's latest
//! policy one motion primitive at a time, and streams every finished transition, tagged
//! `real`, to the learner. Real samples are the scarcest thing in the project: each batch is
//! journaled on disk before it is sent and stays there until the learner acknowledges it.
//!
//! - [`hardware`]: the [`hardware::Hardware`] trait, the virtual robot and the Pi backend.
//! - [`control`]: the 60 Hz loop; [`safety`]: when it stops; [`jitter`]: its timing.
//! - [`journal`]: the crash-safe, bounded, append-only journal.
//! - [`node`]: the process (Zenoh wiring, courier, signals); [`config`]: its config file.

pub mod cli;
pub mod config;
pub mod control;
pub mod hardware;
pub mod jitter;
pub mod journal;
pub mod node;
pub mod safety;

pub use config::BridgeConfig;
pub use node::{Bridge, BridgeSummary};

/// Waits for SIGINT, SIGTERM or the duration (seconds).
pub async fn wait_for_stop(duration: Option<f64>) {
    use tokio::signal::unix::{signal, SignalKind};
    let mut term = match signal(SignalKind::terminate()) {
        Ok(t) => t,
        Err(e) => return tracing::error!("cannot listen for SIGTERM: {e}"),
    };
    let timer = async {
        match duration {
            Some(s) => tokio::time::sleep(std::time::Duration::from_secs_f64(s.max(0.0))).await,
            None => std::future::pending().await,
        }
    };
    tokio::select! {
        _ = tokio::signal::ctrl_c() => tracing::info!("SIGINT: stopping"),
        _ = term.recv() => tracing::info!("SIGTERM: stopping"),
        _ = timer => tracing::info!("duration elapsed: stopping"),
    }
}
