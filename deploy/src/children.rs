//! Child processes of `snakectl up`: spawned in their own process group (so a terminal's
//! Ctrl-C reaches only snakectl, which then stops them in order), stopped with SIGTERM and
//! a bounded wait, killed on drop.

use std::fs::File;
use std::path::Path;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

/// A running child; SIGKILLed on drop if still running.
pub struct ChildProc {
    /// A label for messages (`learner`, `w0` ...).
    pub name: String,
    child: Child,
}

impl ChildProc {
    /// Spawns `exe args...` with stdout to `<log_dir>/<name>.out` and stderr to `.log`.
    pub fn spawn(name: &str, exe: &Path, args: &[String], log_dir: &Path) -> anyhow::Result<Self> {
        use std::os::unix::process::CommandExt;
        let out = File::create(log_dir.join(format!("{name}.out")))?;
        let err = File::create(log_dir.join(format!("{name}.log")))?;
        let child = Command::new(exe)
            .args(args)
            .stdin(Stdio::null())
            .stdout(out)
            .stderr(err)
            .process_group(0)
            .spawn()
            .map_err(|e| anyhow::anyhow!("spawning {name} ({}): {e}", exe.display()))?;
        Ok(ChildProc {
            name: name.to_owned(),
            child,
        })
    }

    /// Its exit status, if it has exited.
    pub fn exited(&mut self) -> Option<ExitStatus> {
        self.child.try_wait().ok().flatten()
    }

    /// Sends SIGTERM (the children checkpoint / drain and exit).
    pub fn terminate(&self) {
        send_signal(self.child.id(), libc::SIGTERM);
    }

    /// SIGKILLs it and reaps it (a crash, as far as the others can tell).
    pub fn kill(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }

    /// Waits up to `limit` for the exit, then SIGKILLs. Returns the status if it exited.
    pub fn wait_or_kill(&mut self, limit: Duration) -> Option<ExitStatus> {
        let deadline = Instant::now() + limit;
        while Instant::now() < deadline {
            if let Some(s) = self.exited() {
                return Some(s);
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        tracing::warn!("{} did not stop within {limit:?}: killing it", self.name);
        self.kill();
        None
    }
}

impl Drop for ChildProc {
    fn drop(&mut self) {
        if self.exited().is_none() {
            self.kill();
        }
    }
}

/// Sends `signal` to process `pid`.
pub fn send_signal(pid: u32, signal: libc::c_int) {
    // SAFETY: kill(2) has no memory-safety preconditions; a stale pid only yields ESRCH.
    unsafe {
        libc::kill(pid as libc::pid_t, signal);
    }
}

/// A loopback TCP port that was free a moment ago (the small race is tolerated).
pub fn free_port() -> anyhow::Result<u16> {
    Ok(std::net::TcpListener::bind("127.0.0.1:0")?
        .local_addr()?
        .port())
}
