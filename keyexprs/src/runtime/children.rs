//! Child processes for the CLI, the benchmarks and the tests: spawned in their own process
//! group (a terminal's Ctrl-C reaches only the parent, which then stops them in order), with
//! stdout and stderr in files, stopped with SIGTERM and a bounded wait, SIGKILLed on drop.
//! Also: a free loopback port, and the last JSON line a child printed (its summary).

use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

/// A running child; SIGKILLed and reaped on drop if still running.
pub struct ChildProc {
    /// A label for messages and the names of its output files (`learner`, `w0` ...).
    pub name: String,
    child: Child,
    stdout: PathBuf,
}

impl ChildProc {
    /// Spawns `exe args...` with stdout to `<log_dir>/<name>.out` and stderr to
    /// `<log_dir>/<name>.log`.
    pub fn spawn(name: &str, exe: &Path, args: &[String], log_dir: &Path) -> anyhow::Result<Self> {
        Self::spawn_with_env(name, exe, args, &[], log_dir)
    }

    /// [`ChildProc::spawn`] with `env` added to the child's environment.
    pub fn spawn_with_env(
        name: &str,
        exe: &Path,
        args: &[String],
        env: &[(&str, &str)],
        log_dir: &Path,
    ) -> anyhow::Result<Self> {
        use std::os::unix::process::CommandExt;
        let stdout = log_dir.join(format!("{name}.out"));
        let out = File::create(&stdout)?;
        let err = File::create(log_dir.join(format!("{name}.log")))?;
        let child = Command::new(exe)
            .args(args)
            .envs(env.iter().copied())
            .stdin(Stdio::null())
            .stdout(out)
            .stderr(err)
            .process_group(0)
            .spawn()
            .map_err(|e| anyhow::anyhow!("spawning {name} ({}): {e}", exe.display()))?;
        Ok(ChildProc {
            name: name.to_owned(),
            child,
            stdout,
        })
    }

    /// Its process id.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Its exit status, if it has exited.
    pub fn exited(&mut self) -> Option<ExitStatus> {
        self.child.try_wait().ok().flatten()
    }

    /// Sends `signal` (a `libc::SIG*` number).
    pub fn signal(&self, signal: libc::c_int) {
        // SAFETY: kill(2) has no memory-safety preconditions; a stale pid only yields ESRCH.
        unsafe {
            libc::kill(self.child.id() as libc::pid_t, signal);
        }
    }

    /// Sends SIGTERM (a node drains, checkpoints and exits).
    pub fn terminate(&self) {
        self.signal(libc::SIGTERM);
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

    /// SIGTERM, then [`ChildProc::wait_or_kill`].
    pub fn stop(&mut self, limit: Duration) -> Option<ExitStatus> {
        self.terminate();
        self.wait_or_kill(limit)
    }

    /// What it has printed on stdout so far, line by line (empty if unreadable).
    pub fn stdout_lines(&self) -> Vec<String> {
        std::fs::read_to_string(&self.stdout)
            .map(|text| text.lines().map(str::to_owned).collect())
            .unwrap_or_default()
    }

    /// The last line of its stdout that is a JSON value and passes `keep` (e.g. its summary).
    pub fn last_json_line(
        &self,
        keep: impl Fn(&serde_json::Value) -> bool,
    ) -> Option<serde_json::Value> {
        last_json_line(&self.stdout, keep)
    }
}

impl Drop for ChildProc {
    fn drop(&mut self) {
        if self.exited().is_none() {
            self.kill();
        }
    }
}

/// The last line of the file `path` that is a JSON value and passes `keep`; `None` if there
/// is none or the file is unreadable.
pub fn last_json_line(
    path: &Path,
    keep: impl Fn(&serde_json::Value) -> bool,
) -> Option<serde_json::Value> {
    let text = std::fs::read_to_string(path).ok()?;
    text.lines().rev().find_map(|l| {
        serde_json::from_str::<serde_json::Value>(l)
            .ok()
            .filter(|v| keep(v))
    })
}

/// A loopback TCP port that was free a moment ago (the small race until a child binds it is
/// tolerated).
pub fn free_port() -> anyhow::Result<u16> {
    Ok(std::net::TcpListener::bind("127.0.0.1:0")?
        .local_addr()?
        .port())
}
