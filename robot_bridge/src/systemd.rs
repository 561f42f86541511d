//! The bridge as a systemd service (`Type=notify`, `WatchdogSec=`, see
//! `deploy/pi/robot-bridge.service`): `READY=1` once every thread runs, `STOPPING=1` at
//! shutdown, and `WATCHDOG=1` from the control loop alone, at half the watchdog interval,
//! so a loop that hangs (rather than dies) is killed and restarted by systemd. Outside
//! systemd (`NOTIFY_SOCKET` unset) all of it does nothing.

use sd_notify::NotifyState;
use std::time::{Duration, Instant};

/// Tells systemd the bridge is ready (every thread runs).
pub(crate) fn ready() {
    notify(NotifyState::Ready);
}

/// Tells systemd the bridge is stopping.
pub(crate) fn stopping() {
    notify(NotifyState::Stopping);
}

fn notify(state: NotifyState<'_>) {
    if let Err(e) = sd_notify::notify(&[state]) {
        tracing::warn!("telling systemd failed: {e}");
    }
}

/// The systemd watchdog as the control loop feeds it.
#[derive(Debug)]
pub(crate) struct Watchdog {
    /// Half of `WatchdogSec=`; `None` without a watchdog.
    every: Option<Duration>,
    last: Option<Instant>,
}

impl Watchdog {
    /// The watchdog systemd asked for (`WATCHDOG_USEC`), if any.
    pub(crate) fn from_env() -> Watchdog {
        let every = sd_notify::watchdog_enabled().map(|d| d / 2);
        if let Some(d) = every {
            tracing::info!(
                every_ms = d.as_millis() as u64,
                "feeding the systemd watchdog"
            );
        }
        Watchdog { every, last: None }
    }

    /// Sends `WATCHDOG=1` if half the interval has passed since the last one.
    pub(crate) fn feed(&mut self, now: Instant) {
        let Some(every) = self.every else { return };
        if self
            .last
            .is_none_or(|t| now.saturating_duration_since(t) >= every)
        {
            self.last = Some(now);
            notify(NotifyState::Watchdog);
        }
    }
}
