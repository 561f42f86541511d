//! # deploy: snakectl and the deployment files
//!
//! - [`up`]: `snakectl up` launches a local cluster (a router in snakectl, the learner and N
//!   sim workers as separate processes on loopback TCP), shows progress, stops it cleanly.
//! - [`watch`]: `snakectl watch policy` prints each policy version as it arrives.
//! - [`status`]: `snakectl status` lists the live nodes from their liveliness tokens.
//! - [`top`]: `snakectl top` shows every live node's rates, lag, drops, rejects, safety.
//! - [`router`]: `snakectl router` runs a Zenoh router.
//! - [`record`] / [`replay`]: `snakectl record` and `snakectl replay` of [`snakelog`] files.
//! - [`render`]: `snakectl render` draws a live learner's type map beside the true terrain.
//! - [`faults`]: `snakectl faults`, the fault suite ([`proxy`] cuts links, [`flood`] attacks).
//! - [`children`]: the child-process guard.
//!
//! The Zenoh configs for real deployments (router, peer, client) are in `deploy/`.

pub mod children;
pub mod faults;
pub mod flood;
pub mod proxy;
pub mod record;
pub mod render;
pub mod replay;
pub mod router;
pub mod snakelog;
pub mod status;
pub mod top;
pub mod up;
pub mod watch;
