//! Log set-up shared by every snake-rl binary: tracing to stderr, filtered by `RUST_LOG`.

use std::io::IsTerminal;

/// Installs the global subscriber: `RUST_LOG` if set, else `default_filter` (for example
/// `"info"`); colours only when stderr is a terminal, so log files stay plain text.
pub fn init_logging(default_filter: &str) {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(default_filter));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .init();
}
