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

/// A budget of log lines per second for events a sender can provoke at will, such as
/// rejected batches: past the budget, lines are counted instead of written, and the count is
/// logged once the next second opens. A flood costs a counter, not a disk of logs.
#[derive(Debug)]
pub struct LogBudget {
    per_second: u32,
    window_start: std::time::Instant,
    used: u32,
    suppressed: u64,
}

impl LogBudget {
    /// At most `per_second` lines a second.
    pub fn new(per_second: u32) -> LogBudget {
        LogBudget {
            per_second,
            window_start: std::time::Instant::now(),
            used: 0,
            suppressed: 0,
        }
    }

    /// Whether a line about `what` may be written now. When a new second opens after lines
    /// were held back, says how many first.
    pub fn allow(&mut self, what: &str) -> bool {
        if self.window_start.elapsed() >= std::time::Duration::from_secs(1) {
            if self.suppressed > 0 {
                tracing::warn!(
                    "{} more {what} not logged in the last second",
                    self.suppressed
                );
            }
            self.window_start = std::time::Instant::now();
            self.used = 0;
            self.suppressed = 0;
        }
        if self.used < self.per_second {
            self.used += 1;
            true
        } else {
            self.suppressed += 1;
            false
        }
    }

    /// Lines held back in the current second.
    pub fn suppressed(&self) -> u64 {
        self.suppressed
    }
}

#[cfg(test)]
mod tests {
    use super::LogBudget;

    #[test]
    fn lines_past_the_budget_are_counted_not_written() {
        let mut b = LogBudget::new(3);
        let written = (0..1000).filter(|_| b.allow("rejections")).count();
        assert_eq!((written, b.suppressed()), (3, 997));
    }
}
