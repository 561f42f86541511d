//! # deploy: snakectl, the fault suite and the deployment files
//!
//! - [`acl`]: the access-control list of a fleet, node by node (`snakectl acl`).
//! - [`cmd`]: the `snakectl` subcommands, one file each (`up`, `watch`, `status`, `top`,
//!   `acl`, `router`, `record`, `replay`, `render`, `faults`, and `learner`, `sim-worker`,
//!   `robot-bridge` running those crates' nodes).
//! - [`faults`]: the fault suite (its cluster, the tap, the hostile floods, the cut proxy,
//!   the report).
//! - [`snakelog`]: the `.snakelog` recording format that `record` writes and `replay` reads.
//!
//! The Zenoh configs for real deployments (router, peer, client, access control) are in
//! `deploy/`.

pub mod acl;
pub mod cmd;
pub mod faults;
pub mod snakelog;
