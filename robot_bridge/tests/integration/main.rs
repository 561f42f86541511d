//! The robot bridge's integration tests that leave the process's environment alone: real
//! `robot-bridge`, learner and sim-worker processes, in-process bridges on the virtual robot,
//! and the sim-to-real fine-tuning check, one module per concern. They are one test binary,
//! so that the harness and what it instantiates of Zenoh, tokio and Rapier compile and link
//! once. `startup` and `supervision` set `SNAKE_FAULT_SWITCHES` in the process, and
//! `safety_stops` times the control loop to the millisecond, so each stays a binary of its
//! own.

#[path = "../common/mod.rs"]
mod common;

mod displacement;
mod outage;
mod sim_to_real;
mod systemd;
