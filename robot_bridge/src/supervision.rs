//! No thread dies alone behind a live process. The control thread, the courier thread, the
//! e-stop file thread, the signal task and the policy re-query task each hold a
//! [`ThreadGuard`]. When one ends, by returning, by an error (the journal's ENOSPC) or by a
//! panic, its guard asks the loop to stop (it vents) and tells the [`ThreadWatch`].
//! [`crate::Bridge::run`] waits on the watch beside the stop signals, so a thread that ends
//! before a stop was asked for shuts the bridge down and makes the process exit non-zero,
//! for systemd to restart it.

use crate::inputs::Inputs;
use std::sync::{Arc, Mutex};
use tokio::sync::Notify;

/// Which bridge thread ended first, and a wake-up for whoever waits on it.
#[derive(Debug)]
pub(crate) struct ThreadWatch {
    first_ended: Mutex<Option<&'static str>>,
    notify: Notify,
    inputs: Arc<Inputs>,
}

impl ThreadWatch {
    /// A watch whose guards stop the loop of `inputs`.
    pub(crate) fn new(inputs: Arc<Inputs>) -> Arc<ThreadWatch> {
        Arc::new(ThreadWatch {
            first_ended: Mutex::new(None),
            notify: Notify::new(),
            inputs,
        })
    }

    /// The loop's inputs, which the guards stop.
    pub(crate) fn inputs(&self) -> &Arc<Inputs> {
        &self.inputs
    }

    /// A guard for the thread `name`, to be held for the thread's whole life.
    pub(crate) fn guard(self: &Arc<Self>, name: &'static str) -> ThreadGuard {
        ThreadGuard {
            name,
            watch: self.clone(),
        }
    }

    /// Resolves with the name of the first thread that ended.
    pub(crate) async fn first_end(&self) -> &'static str {
        loop {
            // `notify_one` leaves a permit when nobody waits yet: no end is missed.
            if let Some(name) = *self.first_ended.lock().unwrap_or_else(|e| e.into_inner()) {
                return name;
            }
            self.notify.notified().await;
        }
    }
}

/// Held by a bridge thread; dropping it (the thread ended, however) stops the loop and
/// tells the [`ThreadWatch`].
pub(crate) struct ThreadGuard {
    name: &'static str,
    watch: Arc<ThreadWatch>,
}

impl Drop for ThreadGuard {
    fn drop(&mut self) {
        if std::thread::panicking() {
            tracing::error!(thread = self.name, "the thread panicked: venting");
        }
        self.watch.inputs.request_stop();
        self.watch
            .first_ended
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .get_or_insert(self.name);
        self.watch.notify.notify_one();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::Ordering;

    #[tokio::test]
    async fn the_first_thread_to_end_is_named_and_stops_the_loop() {
        let inputs = Arc::new(Inputs::default());
        let watch = ThreadWatch::new(inputs.clone());
        let courier = watch.guard("courier");
        let control = watch.guard("control");
        drop(courier);
        assert!(inputs.stop.load(Ordering::Acquire));
        drop(control);
        assert_eq!(watch.first_end().await, "courier");
    }

    #[tokio::test]
    async fn a_panicking_thread_ends_its_guard() {
        let inputs = Arc::new(Inputs::default());
        let watch = ThreadWatch::new(inputs.clone());
        let guard = watch.guard("control");
        let thread = std::thread::spawn(move || {
            let _guard = guard;
            panic!("test panic");
        });
        assert!(thread.join().is_err());
        let name = tokio::time::timeout(std::time::Duration::from_secs(5), watch.first_end())
            .await
            .expect("the watch never heard of the panic");
        assert_eq!(name, "control");
        assert!(inputs.stop.load(Ordering::Acquire));
    }
}
