//! The stop signal every long-running node and tool obeys.

use std::time::Duration;

/// Waits for SIGINT, SIGTERM or the duration (seconds; `None` waits for a signal only).
pub async fn wait_for_stop(duration: Option<f64>) {
    let mut term = match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
        Ok(t) => t,
        Err(e) => {
            tracing::error!("cannot listen for SIGTERM: {e}");
            return;
        }
    };
    let timer = async {
        match duration {
            Some(s) => tokio::time::sleep(Duration::from_secs_f64(s.max(0.0))).await,
            None => std::future::pending().await,
        }
    };
    tokio::select! {
        _ = tokio::signal::ctrl_c() => tracing::info!("SIGINT: stopping"),
        _ = term.recv() => tracing::info!("SIGTERM: stopping"),
        _ = timer => tracing::info!("duration elapsed: stopping"),
    }
}

/// Prints a node's summary as one JSON line on stdout: the last line every process prints
/// when it stops, which the tools and tests read.
pub fn print_summary(summary: &impl serde::Serialize) -> serde_json::Result<()> {
    println!("{}", serde_json::to_string(summary)?);
    Ok(())
}
