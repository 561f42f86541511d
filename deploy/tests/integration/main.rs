//! deploy's integration tests: real `snakectl` processes, routers, browsers and Python
//! scripts on loopback (and in network namespaces), one module per concern. They are one
//! test binary, not one per file, so that the harness in `common` and what it instantiates
//! of Zenoh and tokio compile and link once. None of them changes the process's
//! environment, so the test threads may run any two side by side.

mod common;

mod acl;
mod acl_tls;
mod across_hosts;
mod cluster;
mod corpus;
mod dashboard;
mod deadman;
mod estop;
mod faults;
mod faults_can_fail;
mod mesh;
mod node_ids;
mod python_examples;
mod record_replay;
mod render;
mod router;
mod start_order;
mod systemd_units;
mod top;
