//! The snake-rl wire contract: every Zenoh key expression and wire message (filled by the distributed-loop issue).
