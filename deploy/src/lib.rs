//! Deployment tooling: snakectl, Zenoh configs, systemd units (filled by the distributed-loop issue).
