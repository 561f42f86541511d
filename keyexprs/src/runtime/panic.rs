//! No thread dies alone behind a live process: after [`exit_on_panic`], a panic on any
//! thread ends the whole process, so that its liveliness token disappears and its supervisor
//! (systemd, `snakectl up`, the fault suite) sees it gone and restarts it.

/// The exit status of a process ended by a panic (`EX_SOFTWARE` of sysexits.h).
pub const EXIT_PANIC: i32 = 70;

/// Installs a panic hook that reports the panic as the default hook does, logs it, and exits
/// the process with [`EXIT_PANIC`]. Destructors do not run, so only a process that holds
/// nothing needing a clean release (the learner: its checkpoints are atomic files and its
/// acks follow them) may call it.
pub fn exit_on_panic() {
    let report = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        report(info);
        let thread = std::thread::current();
        let name = thread.name().unwrap_or("unnamed");
        tracing::error!("thread {name:?} panicked: exiting with status {EXIT_PANIC}");
        std::process::exit(EXIT_PANIC);
    }));
}
