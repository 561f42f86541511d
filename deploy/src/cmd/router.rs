//! `snakectl router`: a Zenoh router that peers and clients on other machines connect to.
//!
//! Secure by default: a router that would listen on anything but loopback (or a Unix socket)
//! with no access-control list is refused, unless `--insecure` says so. `snakectl acl` writes
//! the access-controlled config.

use keyexprs::runtime::{Mode, ZenohArgs};
use std::net::IpAddr;

/// The router's default endpoint when `--listen` is not given.
const DEFAULT_ROUTER_ENDPOINT: &str = "tcp/127.0.0.1:7447";

/// Options of `snakectl router`.
#[derive(Debug, Clone, clap::Args)]
pub struct RouterArgs {
    /// Zenoh: `--listen` [default: tcp/127.0.0.1:7447], or `--zenoh-config` (for other
    /// machines: the access-controlled config that `snakectl acl` writes).
    #[command(flatten)]
    pub zenoh: ZenohArgs,
    /// Listen beyond loopback without an access-control list. Anyone who reaches the
    /// endpoint may then put and read every key of every fleet: transitions, policies, the
    /// robot's pose and its e-stop. For a closed lab network only.
    #[arg(long)]
    pub insecure: bool,
}

/// The router options: `args` with the mode forced to router, listening on
/// [`DEFAULT_ROUTER_ENDPOINT`] unless `--listen` or a config file says otherwise.
fn router_args(args: &ZenohArgs) -> ZenohArgs {
    let mut args = args.clone();
    args.mode = Some(Mode::Router);
    if args.listen.is_empty() && args.zenoh_config.is_none() {
        args.listen = vec![DEFAULT_ROUTER_ENDPOINT.to_owned()];
    }
    args
}

/// Opens a router session (with the listen defaults of `router_args`). Unless `insecure`,
/// refuses to listen beyond loopback without access control (see [`exposed_endpoints`]).
pub async fn open_router(args: &ZenohArgs, insecure: bool) -> anyhow::Result<zenoh::Session> {
    let config = router_args(args)
        .config()
        .map_err(anyhow::Error::from_boxed)?;
    let exposed = exposed_endpoints(&config)?;
    if !exposed.is_empty() {
        let list = exposed.join(", ");
        anyhow::ensure!(
            insecure,
            "refusing to listen on {list} without an access-control list: any host that \
             reaches it could put and read every key, including the robot's pose and e-stop. \
             Give the router config `snakectl acl` writes (--zenoh-config, see deploy/README.md), \
             listen on loopback, or pass --insecure for a closed lab network"
        );
        tracing::warn!("--insecure: listening on {list} with no access control");
        eprintln!(
            "warning: --insecure: {list} has no access control; any host that reaches it may \
             put and read every key (transitions, policies, the robot's pose and e-stop)"
        );
    }
    zenoh::open(config).await.map_err(anyhow::Error::from_boxed)
}

/// The listen endpoints of `config` that other machines can reach, when `config` has no
/// access control (`access_control/enabled`); empty when it has, or when every endpoint is
/// loopback or a Unix socket.
fn exposed_endpoints(config: &zenoh::Config) -> anyhow::Result<Vec<String>> {
    let acl = config
        .get_json("access_control/enabled")
        .is_ok_and(|v| v.trim() == "true");
    if acl {
        return Ok(Vec::new());
    }
    let json = config
        .get_json("listen/endpoints")
        .map_err(|e| anyhow::anyhow!("reading listen/endpoints: {e}"))?;
    // Either a list, or one list per mode (`{router: [...], peer: [...]}`).
    let endpoints: Vec<String> = match serde_json::from_str::<serde_json::Value>(&json)? {
        serde_json::Value::Object(per_mode) => per_mode
            .get("router")
            .cloned()
            .map(serde_json::from_value)
            .transpose()?
            .unwrap_or_default(),
        list => serde_json::from_value(list)?,
    };
    Ok(endpoints.into_iter().filter(|e| !is_local(e)).collect())
}

/// Whether only this machine can reach `endpoint`: a Unix socket, or a loopback address
/// (`127.0.0.0/8`, `::1`, `localhost`). A host name other than `localhost` counts as
/// reachable (it is not resolved).
fn is_local(endpoint: &str) -> bool {
    let endpoint = endpoint.split(['?', '#']).next().unwrap_or_default();
    let Some((proto, address)) = endpoint.split_once('/') else {
        return false;
    };
    if proto.starts_with("unixsock") {
        return true;
    }
    let host = address.rsplit_once(':').map_or(address, |(h, _port)| h);
    let host = host.trim_start_matches('[').trim_end_matches(']');
    host == "localhost" || host.parse::<IpAddr>().is_ok_and(|ip| ip.is_loopback())
}

/// Runs a router until SIGINT/SIGTERM.
pub(super) async fn run(args: &RouterArgs) -> anyhow::Result<()> {
    let endpoints = router_args(&args.zenoh)
        .config()
        .and_then(|c| c.get_json("listen/endpoints"))
        .unwrap_or_else(|_| "?".into());
    let session = open_router(&args.zenoh, args.insecure).await?;
    println!("zenoh router {} listening on {endpoints}", session.zid());
    keyexprs::runtime::wait_for_stop(None).await;
    session.close().await.map_err(anyhow::Error::from_boxed)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_loopback_and_unix_sockets_are_local() {
        for e in [
            "tcp/127.0.0.1:7447",
            "tcp/127.3.4.5:1",
            "tls/localhost:7447",
            "tcp/[::1]:7447",
            "tcp/127.0.0.1:7447#iface=lo",
            "unixsock-stream//tmp/zenoh.sock",
        ] {
            assert!(is_local(e), "{e}");
        }
        for e in [
            "tcp/0.0.0.0:7447",
            "tcp/[::]:7447",
            "tls/192.168.1.10:7447",
            "tcp/lab-router:7447",
            "tcp/198.18.0.1:7447",
            "garbage",
        ] {
            assert!(!is_local(e), "{e}");
        }
    }

    fn exposed(args: ZenohArgs, acl: bool) -> Vec<String> {
        let mut c = router_args(&args).config().unwrap();
        if acl {
            c.insert_json5("access_control/enabled", "true").unwrap();
        }
        exposed_endpoints(&c).unwrap()
    }

    #[test]
    fn a_router_beyond_loopback_needs_access_control() {
        let on = |e: &str| ZenohArgs::router_on("f", e);
        assert!(exposed(ZenohArgs::default(), false).is_empty()); // the loopback default
        assert!(exposed(on("tcp/127.0.0.1:7000"), false).is_empty());
        assert_eq!(exposed(on("tcp/0.0.0.0:7000"), false), ["tcp/0.0.0.0:7000"]);
        assert!(exposed(on("tcp/0.0.0.0:7000"), true).is_empty());
        // The shipped access-controlled configs pass; the plain template listens on loopback.
        let file = |f: &str| ZenohArgs {
            zenoh_config: Some(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(f)),
            ..ZenohArgs::default()
        };
        for f in ROUTER_CONFIGS {
            assert!(exposed(file(f), false).is_empty(), "{f}");
        }
    }

    /// The shipped configs of nodes that are not routers, in `deploy/`.
    const NODE_CONFIGS: [&str; 5] = [
        "zenoh-peer.json5",
        "zenoh-client.json5",
        "pi/zenoh-pi.json5",
        "acl/client.json5",
        "acl/client-tls.json5",
    ];

    /// The shipped router configs, in `deploy/`.
    const ROUTER_CONFIGS: [&str; 5] = [
        "zenoh-router.json5",
        "acl/router.json5",
        "acl/router-tls.json5",
        "acl/site-a.json5",
        "acl/site-b.json5",
    ];

    #[test]
    fn a_site_router_dials_its_hub_for_ever() {
        let dir = env!("CARGO_MANIFEST_DIR");
        let c = zenoh::Config::from_file(format!("{dir}/acl/site-b.json5")).unwrap();
        assert_eq!(c.get_json("connect/timeout_ms").unwrap(), "-1");
        assert_eq!(c.get_json("connect/exit_on_failure").unwrap(), "false");
        let hub = zenoh::Config::from_file(format!("{dir}/acl/site-a.json5")).unwrap();
        assert_eq!(hub.get_json("connect/endpoints").unwrap(), "[]");
    }

    #[test]
    fn every_shipped_node_config_waits_for_its_router() {
        let dir = env!("CARGO_MANIFEST_DIR");
        for f in NODE_CONFIGS {
            let c = zenoh::Config::from_file(format!("{dir}/{f}")).unwrap();
            assert_eq!(c.get_json("connect/timeout_ms").unwrap(), "-1", "{f}");
            assert_eq!(
                c.get_json("connect/exit_on_failure").unwrap(),
                "false",
                "{f}"
            );
            assert_eq!(
                c.get_json("transport/link/tx/queue/congestion_control/block/wait_before_close")
                    .unwrap(),
                keyexprs::runtime::NODE_BLOCK_WAIT_US.to_string(),
                "{f}"
            );
        }
    }

    #[test]
    fn every_shipped_config_caps_the_message_size() {
        let dir = env!("CARGO_MANIFEST_DIR");
        for f in NODE_CONFIGS.into_iter().chain(ROUTER_CONFIGS) {
            let c = zenoh::Config::from_file(format!("{dir}/{f}")).unwrap();
            assert_eq!(
                c.get_json("transport/link/rx/max_message_size").unwrap(),
                keyexprs::runtime::MAX_MESSAGE_BYTES.to_string(),
                "{f}"
            );
            // Only a config with access control listens beyond loopback.
            let listen = c.get_json("listen/endpoints").unwrap();
            let acl = c.get_json("access_control/enabled").unwrap() == "true";
            assert!(!listen.contains("0.0.0.0") || acl, "{f}: {listen}");
        }
    }
}
