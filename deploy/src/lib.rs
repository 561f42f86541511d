//! # deploy: snakectl, the fault suite and the deployment files
//!
//! - [`acl`]: the access-control list of a fleet, node by node, and of a mesh of site
//!   routers (`snakectl acl`).
//! - [`cmd`]: the `snakectl` subcommands, one file each (`up`, `watch`, `status`, `top`,
//!   `acl`, `router`, `record`, `replay`, `render`, `faults`, `relay`, `link-probe`,
//!   `bench-fleet`, and `learner`, `sim-worker`, `robot-bridge` running those crates' nodes).
//! - [`dashboard`]: what `snakectl dashboard` gathers from a fleet and serves to a browser.
//! - [`faults`]: the fault suite (its cluster, the tap, the hostile floods, the report).
//! - [`relay`]: a TCP relay standing in for a link (delay, jitter, stalls, cuts).
//! - [`lab`]: test hosts on one machine, one network namespace each.
//! - [`recording`]: the MCAP recordings that `record` writes and `replay` and
//!   `render --recording` read.
//!
//! The Zenoh configs for real deployments (router, peer, client, access control) are in
//! `deploy/`.

pub mod acl;
pub mod cmd;
pub mod dashboard;
pub mod faults;
pub mod lab;
pub mod recording;
pub mod relay;
