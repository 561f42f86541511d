//! The newest admissible policy, written by the Zenoh callbacks and read by the acting loop.

use keyexprs::{Policy, PolicyGate};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

/// The newest policy that passed the [`PolicyGate`].
pub struct PolicySlot {
    latest: Mutex<Option<Arc<Policy>>>,
    version: AtomicU64,
    gate: PolicyGate,
}

impl PolicySlot {
    /// An empty slot admitting through `gate`.
    pub fn new(gate: PolicyGate) -> Self {
        PolicySlot {
            latest: Mutex::new(None),
            version: AtomicU64::new(0),
            gate,
        }
    }

    /// Takes `payload` if it is an admissible policy newer than the one held.
    pub fn offer(&self, payload: &[u8]) {
        let p = match self.gate.admit(payload) {
            Ok(p) => p,
            Err(e) => return tracing::warn!("ignoring a policy: {e}"),
        };
        let mut latest = self.latest.lock().unwrap_or_else(|e| e.into_inner());
        if p.version > self.version.load(Ordering::Acquire) {
            self.version.store(p.version, Ordering::Release);
            *latest = Some(Arc::new(p));
        }
    }

    /// The newest policy if its version is above `held`.
    pub fn newer_than(&self, held: u64) -> Option<Arc<Policy>> {
        if self.version.load(Ordering::Acquire) <= held {
            return None;
        }
        let latest = self.latest.lock().unwrap_or_else(|e| e.into_inner());
        latest.clone().filter(|p| p.version > held)
    }
}
