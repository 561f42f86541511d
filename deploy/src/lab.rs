//! A lab of test hosts on one machine: one Linux network namespace per host, each joined by
//! a veth pair to a switch (a Linux bridge in a namespace of its own), with addresses from
//! the benchmarking range 198.18.0.0/15 that exist only inside these namespaces: no host has
//! a route out, and no interface of the machine's own namespace is touched. Rates are
//! limited with `tbf` on a host's interface; delay, jitter and stalls come from
//! `snakectl relay` ([`crate::relay`]) run inside a host, since this kernel has no `netem`.
//!
//! Needs root and `ip` (iproute2). [`Lab::new`] fails with a message that says so when
//! namespaces cannot be made; it never falls back to loopback. Dropping the lab deletes
//! every namespace it made (their interfaces go with them), also when a test panics;
//! processes started with [`Host::spawn`] are [`ChildProc`]s, killed when dropped, so drop
//! them before the lab.

use anyhow::Context;
use keyexprs::runtime::ChildProc;
use std::path::Path;
use std::process::Command;

/// The /24 every lab host's address is in: `198.18.0.<n>`.
const SUBNET: &str = "198.18.0";

/// Runs `ip ARGS`, failing with its stderr.
fn ip(args: &[&str]) -> anyhow::Result<()> {
    let out = Command::new("ip")
        .args(args)
        .output()
        .context("running `ip` (iproute2): the lab needs it")?;
    anyhow::ensure!(
        out.status.success(),
        "`ip {}` failed: {}",
        args.join(" "),
        String::from_utf8_lossy(&out.stderr).trim()
    );
    Ok(())
}

/// Runs `tc ARGS` inside namespace `ns`.
fn tc(ns: &str, args: &[&str]) -> anyhow::Result<()> {
    let mut all = vec!["netns", "exec", ns, "tc"];
    all.extend_from_slice(args);
    ip(&all)
}

/// The namespaces of one lab; deleted on drop.
pub struct Lab {
    tag: String,
    switch: String,
    hosts: Vec<String>,
}

/// One host of a [`Lab`].
#[derive(Debug, Clone)]
pub struct Host {
    /// Its name in the lab (`router`, `siteb` ...).
    pub name: String,
    /// Its network namespace.
    pub ns: String,
    /// Its address, `198.18.0.<n>`.
    pub addr: String,
}

impl Lab {
    /// A lab whose namespaces are named `<tag>-...` (keep `tag` short and unique, e.g.
    /// with the test's process id), with its switch up.
    pub fn new(tag: &str) -> anyhow::Result<Lab> {
        let switch = format!("{tag}-sw");
        ip(&["netns", "add", &switch]).with_context(|| {
            "the lab makes network namespaces, which needs root and a kernel that allows them"
        })?;
        let lab = Lab {
            tag: tag.to_owned(),
            switch,
            hosts: Vec::new(),
        };
        let sw = lab.switch.as_str();
        ip(&["-n", sw, "link", "add", "br0", "type", "bridge"])?;
        ip(&["-n", sw, "link", "set", "br0", "up"])?;
        Ok(lab)
    }

    /// Adds host `name` as `198.18.0.<n>` (`n` in 1..=254, unique in the lab), with its
    /// loopback and its link to the switch up.
    pub fn host(&mut self, name: &str, n: u8) -> anyhow::Result<Host> {
        anyhow::ensure!((1..=254).contains(&n), "host number {n} is not in 1..=254");
        let ns = format!("{}-{name}", self.tag);
        ip(&["netns", "add", &ns])?;
        self.hosts.push(ns.clone());
        let (inside, outside) = (format!("h{n}"), format!("s{n}"));
        // The pair is made inside the switch's namespace; one end then moves to the host.
        let sw = self.switch.as_str();
        ip(&[
            "-n", sw, "link", "add", &outside, "type", "veth", "peer", "name", &inside,
        ])?;
        ip(&[
            "-n", sw, "link", "set", &inside, "netns", &ns, "name", "eth0",
        ])?;
        ip(&["-n", sw, "link", "set", &outside, "master", "br0"])?;
        ip(&["-n", sw, "link", "set", &outside, "up"])?;
        let addr = format!("{SUBNET}.{n}");
        ip(&[
            "-n",
            &ns,
            "addr",
            "add",
            &format!("{addr}/24"),
            "dev",
            "eth0",
        ])?;
        ip(&["-n", &ns, "link", "set", "lo", "up"])?;
        ip(&["-n", &ns, "link", "set", "eth0", "up"])?;
        Ok(Host {
            name: name.to_owned(),
            ns,
            addr,
        })
    }
}

impl Drop for Lab {
    fn drop(&mut self) {
        for ns in self.hosts.iter().chain([&self.switch]) {
            if let Err(e) = ip(&["netns", "del", ns]) {
                eprintln!("lab: {e}");
            }
        }
    }
}

impl Host {
    /// Starts `exe args...` inside this host (`ip netns exec`), its stdout and stderr in
    /// `<log_dir>/<name>.out` and `.log`.
    pub fn spawn(
        &self,
        name: &str,
        exe: &Path,
        args: &[String],
        log_dir: &Path,
    ) -> anyhow::Result<ChildProc> {
        let mut all = vec![
            "netns".to_owned(),
            "exec".to_owned(),
            self.ns.clone(),
            exe.display().to_string(),
        ];
        all.extend_from_slice(args);
        ChildProc::spawn(name, Path::new("ip"), &all, log_dir)
    }

    /// Limits what this host sends to `rate_kbit` kbit/s with `tbf` (`burst_bytes` of
    /// burst, at most `latency_ms` of queue before drops).
    pub fn limit_rate(
        &self,
        rate_kbit: u32,
        burst_bytes: u32,
        latency_ms: u32,
    ) -> anyhow::Result<()> {
        tc(
            &self.ns,
            &[
                "qdisc",
                "add",
                "dev",
                "eth0",
                "root",
                "tbf",
                "rate",
                &format!("{rate_kbit}kbit"),
                "burst",
                &burst_bytes.to_string(),
                "latency",
                &format!("{latency_ms}ms"),
            ],
        )
    }

    /// Takes this host's link down (`false`) or up again (`true`): a partition of the host.
    pub fn set_link(&self, up: bool) -> anyhow::Result<()> {
        let state = if up { "up" } else { "down" };
        ip(&["-n", &self.ns, "link", "set", "eth0", state])
    }

    /// `tcp/<addr>:<port>`.
    pub fn endpoint(&self, port: u16) -> String {
        format!("tcp/{}:{port}", self.addr)
    }
}
