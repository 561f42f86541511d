//! Real-time priority for the control thread alone (the config's `control_priority`):
//! `SCHED_FIFO` at that priority, set by the thread on itself, so the courier's disk writes
//! and the Zenoh runtime's threads keep normal scheduling. The process needs `RLIMIT_RTPRIO`
//! of at least that priority (`LimitRTPRIO=` in the systemd unit) or `CAP_SYS_NICE`.

/// Puts the calling thread under `SCHED_FIFO` at `priority` (1..=99).
pub(crate) fn make_current_thread_realtime(priority: u8) -> std::io::Result<()> {
    let param = libc::sched_param {
        sched_priority: i32::from(priority),
    };
    // SAFETY: `pthread_self` is always valid for the calling thread, and `param` outlives
    // the call.
    let rc = unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param) };
    match rc {
        0 => Ok(()),
        e => Err(std::io::Error::from_raw_os_error(e)),
    }
}

/// The calling thread's scheduling policy and priority.
#[cfg(test)]
fn current_thread_policy() -> (i32, i32) {
    let mut policy = 0;
    let mut param = libc::sched_param { sched_priority: 0 };
    // SAFETY: both out-pointers are valid for the call.
    let rc = unsafe { libc::pthread_getschedparam(libc::pthread_self(), &mut policy, &mut param) };
    assert_eq!(rc, 0);
    (policy, param.sched_priority)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_the_calling_thread_becomes_realtime() {
        let before = current_thread_policy();
        let rt = std::thread::spawn(|| {
            make_current_thread_realtime(10).map(|()| current_thread_policy())
        })
        .join()
        .unwrap();
        // This machine's CI runs as root; elsewhere the limit may refuse it, clearly.
        let rt = rt.expect("SCHED_FIFO refused: run as root or raise RLIMIT_RTPRIO");
        assert_eq!(rt, (libc::SCHED_FIFO, 10));
        assert_eq!(current_thread_policy(), before);
        assert_ne!(before.0, libc::SCHED_FIFO);
    }
}
