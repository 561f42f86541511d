//! The Zenoh options every snake-rl binary takes, and the one place a session is opened.
//!
//! Without a config file a session is built explicitly: multicast scouting off, the given
//! `--listen` endpoints only (none by default, so nothing binds `[::]`), the given
//! `--connect` endpoints, reconnection retried every 250 ms to 1 s, and a node that starts
//! before its router waits for it (`connect/timeout_ms` -1, `connect/exit_on_failure`
//! false: Zenoh's client default is to give up at once). With `--zenoh-config` the file is
//! the base and the flags given as well override it; every shipped config waits the same
//! way.

use clap::{Args, ValueEnum};
use std::path::PathBuf;
use zenoh::{Config, Session, Wait};

/// The largest message a session reassembles (`transport/link/rx/max_message_size`, Zenoh's
/// default being 1 GiB): 4 MiB, far above any snake-rl message (a batch of 10,000
/// transitions is about 250 KiB), so that a hostile sender cannot make a node buffer a
/// gigabyte. Set in every session [`ZenohArgs`] opens unless its config file sets another
/// value, and in every shipped config.
pub const MAX_MESSAGE_BYTES: usize = 4 << 20;

/// How long a node's blocking put (transitions, acks, policies) may wait for room on a
/// link before Zenoh closes the link's session, µs: 15 s where Zenoh's default is 5 s. Set
/// in every session [`ZenohArgs`] opens that is not a router, and in every shipped node
/// config. Measured on a site cut off for 10 s
/// (`deploy/tests/integration/across_hosts.rs`): with 5 s, the worker closed its session
/// while TCP still held the old link, reconnected, and the old link's failure a moment later closed the new session too; the router then refused
/// its reconnections for longer than a 30 s drain, in 5 of 12 runs. With 15 s the
/// old link has failed before the node closes, and the site rejoined 22-23 s after the cut
/// in every run. Routers keep Zenoh's 5 s: a router blocked on one slow node holds back
/// the others. A `--zenoh-config` that sets its own value keeps it.
pub const NODE_BLOCK_WAIT_US: u64 = 15_000_000;

/// The config key of [`NODE_BLOCK_WAIT_US`].
const BLOCK_WAIT_KEY: &str = "transport/link/tx/queue/congestion_control/block/wait_before_close";

/// Zenoh's own default of [`BLOCK_WAIT_KEY`], µs.
const ZENOH_DEFAULT_BLOCK_WAIT: &str = "5000000";

/// Zenoh's own default of `transport/link/rx/max_message_size`.
const ZENOH_DEFAULT_MAX_MESSAGE: &str = "1073741824";

/// How a node joins the Zenoh network.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Mode {
    /// Talks to other peers and routers directly (the default).
    Peer,
    /// Talks only through one router.
    Client,
    /// Routes for others (`snakectl router`, `snakectl up`).
    Router,
}

impl Mode {
    fn as_str(self) -> &'static str {
        match self {
            Mode::Peer => "peer",
            Mode::Client => "client",
            Mode::Router => "router",
        }
    }
}

/// The shared Zenoh command-line options.
#[derive(Debug, Clone, Default, Args)]
pub struct ZenohArgs {
    /// Fleet name: the `<fleet>` segment of every key (`snake/<fleet>/v1/...`).
    #[arg(long, default_value = "default", env = "SNAKE_FLEET")]
    pub fleet: String,
    /// Endpoint to connect to, e.g. `tcp/127.0.0.1:7447` (repeatable).
    #[arg(long, value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// Endpoint to listen on, e.g. `tcp/127.0.0.1:7447` (repeatable; default: none).
    #[arg(long, value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// Zenoh mode [default: peer, or the config file's].
    #[arg(long, value_enum)]
    pub mode: Option<Mode>,
    /// A Zenoh JSON5 config file (see deploy/zenoh-*.json5); the flags above override it.
    #[arg(long = "zenoh-config", value_name = "FILE")]
    pub zenoh_config: Option<PathBuf>,
}

impl ZenohArgs {
    /// Arguments that connect to `endpoint` in peer mode, for a node started by a tool.
    pub fn connecting_to(fleet: &str, endpoint: &str) -> Self {
        ZenohArgs {
            fleet: fleet.to_owned(),
            connect: vec![endpoint.to_owned()],
            ..ZenohArgs::default()
        }
    }

    /// Arguments of a client of the router at `endpoint`: how a tool, a benchmark or a test
    /// connects the nodes it starts (`ZenohArgs::client_of(f, e).to_cli()`).
    pub fn client_of(fleet: &str, endpoint: &str) -> Self {
        ZenohArgs {
            mode: Some(Mode::Client),
            ..Self::connecting_to(fleet, endpoint)
        }
    }

    /// Arguments of a router listening on `endpoint`: the hub a tool or a test runs in its
    /// own process for nodes that connect to it as clients.
    pub fn router_on(fleet: &str, endpoint: &str) -> Self {
        ZenohArgs {
            fleet: fleet.to_owned(),
            listen: vec![endpoint.to_owned()],
            mode: Some(Mode::Router),
            ..ZenohArgs::default()
        }
    }

    /// These options as command-line arguments, to hand to a child process.
    pub fn to_cli(&self) -> Vec<String> {
        let mut out = vec!["--fleet".to_owned(), self.fleet.clone()];
        for e in &self.connect {
            out.extend(["--connect".to_owned(), e.clone()]);
        }
        for e in &self.listen {
            out.extend(["--listen".to_owned(), e.clone()]);
        }
        if let Some(m) = self.mode {
            out.extend(["--mode".to_owned(), m.as_str().to_owned()]);
        }
        if let Some(p) = &self.zenoh_config {
            out.extend(["--zenoh-config".to_owned(), p.display().to_string()]);
        }
        out
    }

    /// The Zenoh config these options describe.
    pub fn config(&self) -> zenoh::Result<Config> {
        let mut c = match &self.zenoh_config {
            Some(path) => Config::from_file(path)
                .map_err(|e| format!("zenoh config {}: {e}", path.display()))?,
            None => {
                let mut c = Config::default();
                c.insert_json5("scouting/multicast/enabled", "false")?;
                c.insert_json5("listen/endpoints", "[]")?;
                c.insert_json5(
                    "connect/retry",
                    "{period_init_ms: 250, period_max_ms: 1000, period_increase_factor: 2}",
                )?;
                c.insert_json5("connect/timeout_ms", "-1")?;
                c.insert_json5("connect/exit_on_failure", "false")?;
                c.insert_json5("mode", "\"peer\"")?;
                c
            }
        };
        if c.get_json("transport/link/rx/max_message_size")? == ZENOH_DEFAULT_MAX_MESSAGE {
            c.insert_json5(
                "transport/link/rx/max_message_size",
                &MAX_MESSAGE_BYTES.to_string(),
            )?;
        }
        if let Some(m) = self.mode {
            c.insert_json5("mode", &format!("{:?}", m.as_str()))?;
        }
        if c.get_json("mode")? != "\"router\""
            && c.get_json(BLOCK_WAIT_KEY)? == ZENOH_DEFAULT_BLOCK_WAIT
        {
            c.insert_json5(BLOCK_WAIT_KEY, &NODE_BLOCK_WAIT_US.to_string())?;
        }
        if !self.listen.is_empty() {
            c.insert_json5("listen/endpoints", &json_list(&self.listen))?;
        }
        if !self.connect.is_empty() {
            c.insert_json5("connect/endpoints", &json_list(&self.connect))?;
        }
        Ok(c)
    }

    /// Opens the session. A client whose router is not up yet waits here, logging every
    /// [`WAITING_LOG_EVERY`] that it is still waiting, until a router answers.
    pub async fn open(&self) -> zenoh::Result<Session> {
        let config = self.config()?;
        // Zenoh's open blocks its thread until it is connected (its future is `ready`).
        let mut opening = tokio::task::spawn_blocking(move || zenoh::open(config).wait());
        let started = std::time::Instant::now();
        loop {
            tokio::select! {
                session = &mut opening => return session?,
                _ = tokio::time::sleep(WAITING_LOG_EVERY) => tracing::warn!(
                    connect = ?self.connect,
                    waited_s = started.elapsed().as_secs(),
                    "no router answers yet: still trying"
                ),
            }
        }
    }
}

/// How often [`ZenohArgs::open`] says it is still waiting for a router.
pub const WAITING_LOG_EVERY: std::time::Duration = std::time::Duration::from_secs(5);

fn json_list(items: &[String]) -> String {
    let quoted: Vec<String> = items.iter().map(|s| format!("{s:?}")).collect();
    format!("[{}]", quoted.join(","))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flags_reach_the_config() {
        let args = ZenohArgs {
            fleet: "f".into(),
            connect: vec!["tcp/127.0.0.1:7001".into()],
            listen: vec!["tcp/127.0.0.1:7002".into()],
            mode: Some(Mode::Client),
            zenoh_config: None,
        };
        let c = args.config().unwrap();
        assert_eq!(c.get_json("mode").unwrap(), "\"client\"");
        assert_eq!(
            c.get_json("connect/endpoints").unwrap(),
            "[\"tcp/127.0.0.1:7001\"]"
        );
        assert_eq!(
            c.get_json("listen/endpoints").unwrap(),
            "[\"tcp/127.0.0.1:7002\"]"
        );
        assert_eq!(c.get_json("scouting/multicast/enabled").unwrap(), "false");
        assert_eq!(c.get_json("connect/timeout_ms").unwrap(), "-1");
        assert_eq!(c.get_json("connect/exit_on_failure").unwrap(), "false");
        assert_eq!(
            c.get_json(BLOCK_WAIT_KEY).unwrap(),
            NODE_BLOCK_WAIT_US.to_string()
        );
        let router = ZenohArgs::router_on("f", "tcp/127.0.0.1:7003")
            .config()
            .unwrap();
        assert_eq!(router.get_json(BLOCK_WAIT_KEY).unwrap(), "5000000");
        assert_eq!(
            c.get_json("transport/link/rx/max_message_size").unwrap(),
            MAX_MESSAGE_BYTES.to_string()
        );
        assert_eq!(
            args.to_cli(),
            [
                "--fleet",
                "f",
                "--connect",
                "tcp/127.0.0.1:7001",
                "--listen",
                "tcp/127.0.0.1:7002",
                "--mode",
                "client"
            ]
        );
    }

    #[test]
    fn a_config_file_keeps_its_own_block_wait() {
        let dir = std::env::temp_dir().join(format!("zenoh-args-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let with_own = dir.join("own.json5");
        std::fs::write(
            &with_own,
            "{mode: \"peer\", transport: {link: {tx: {queue: {congestion_control: {block: {wait_before_close: 2000000}}}}}}}",
        )
        .unwrap();
        let without = dir.join("plain.json5");
        std::fs::write(&without, "{mode: \"client\"}").unwrap();
        let read = |path: &std::path::Path| {
            let args = ZenohArgs {
                zenoh_config: Some(path.to_path_buf()),
                ..ZenohArgs::default()
            };
            args.config().unwrap().get_json(BLOCK_WAIT_KEY).unwrap()
        };
        let (own, plain) = (read(&with_own), read(&without));
        std::fs::remove_dir_all(&dir).unwrap();
        assert_eq!(own, "2000000");
        assert_eq!(plain, NODE_BLOCK_WAIT_US.to_string());
    }
}
