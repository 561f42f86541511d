//! `snakectl acl`: writes the access-controlled router config of a fleet from its roster
//! ([`crate::acl::Roster`]): every node its own user, with rules for its own keys only; in a
//! mesh, the config of one site's router.

use crate::acl::{Link, Node, Roster};
use atomic_write_file::AtomicWriteFile;
use std::io::Write;
use std::path::PathBuf;

/// Options of `snakectl acl`.
#[derive(Debug, Clone, clap::Args)]
pub struct AclArgs {
    /// The fleet the router serves; every rule is scoped to `snake/<fleet>/v1/`.
    #[arg(long)]
    pub fleet: String,
    /// A node as ROLE:ID, once per node (roles: learner, sim, robot, pose, operator,
    /// watcher). Its id is its username and the last segment of its keys. In a mesh of
    /// routers, ROLE:ID@SITE: the node is a client of that site's router.
    #[arg(long = "node", value_name = "ROLE:ID[@SITE]", required = true)]
    pub nodes: Vec<Node>,
    /// In a mesh: the site whose router config to write. The learner's site is the hub,
    /// and every other site's router dials it (run once per site).
    #[arg(long)]
    pub site: Option<String>,
    /// How nodes reach the router: `tls` (mutual TLS plus user/password, for any network
    /// you do not control) or `tcp` (user/password in the clear: loopback or a closed lab
    /// network only). A mesh needs `tls`.
    #[arg(long, value_enum, default_value = "tls")]
    pub link: Link,
    /// The router's listen endpoint [default: `<link>/0.0.0.0:7447`].
    #[arg(long)]
    pub listen: Option<String>,
    /// Write the config to this file (atomically) instead of stdout.
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
}

/// Writes the router config.
pub(super) fn run(args: &AclArgs) -> anyhow::Result<()> {
    let roster = Roster::new(&args.fleet, args.nodes.clone())?;
    let listen = args
        .listen
        .clone()
        .unwrap_or_else(|| format!("{}/0.0.0.0:7447", args.link.scheme()));
    let text = roster.router_config(args.link, &listen, args.site.as_deref())?;
    match &args.out {
        Some(path) => {
            let mut f = AtomicWriteFile::open(path)?;
            f.write_all(text.as_bytes())?;
            f.commit()?;
        }
        None => print!("{text}"),
    }
    Ok(())
}
