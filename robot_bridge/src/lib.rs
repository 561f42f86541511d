//! # robot_bridge: the snake's onboard bridge (Raspberry Pi)
//!
//! Drives the valves at 60 Hz, reads the curvature sensors, executes the learner's latest
//! policy one motion primitive at a time, and streams every finished transition, tagged
//! `real`, to the learner. Real samples are the scarcest thing in the project: each batch is
//! journaled on disk before it is sent and stays there until the learner acknowledges it.
//!
//! - [`Bridge`]: the process (starts every thread, shuts down); [`config`]: its config file;
//!   [`cli`]: its command line.
//! - [`hardware`]: the [`hardware::Hardware`] trait, the virtual robot and the Pi backend.
//! - [`control`]: the 60 Hz loop; [`safety`]: when it stops; [`jitter`]: its timing;
//!   [`mdp`]: the snake MDP it acts in.
//! - [`inputs`]: what the loop reads (policy, pose, e-stops) and the Zenoh and local
//!   sources that write it; [`latch`]: the file that holds an e-stop across restarts.
//! - Supervision: a thread that ends before a stop vents the robot and ends the process;
//!   under systemd the control loop feeds its watchdog and runs at real-time priority.
//! - The courier thread batches, journals and publishes the transitions; [`journal`]: the
//!   crash-safe, bounded, append-only journal.

mod bridge;
pub mod cli;
pub mod config;
pub mod control;
mod courier;
mod durable;
pub mod hardware;
pub mod inputs;
pub mod jitter;
pub mod journal;
pub mod latch;
pub mod mdp;
mod realtime;
pub mod safety;
mod supervision;
mod systemd;

pub use bridge::{Bridge, BridgeSummary, STARTUP_STEPS};
pub use config::BridgeConfig;
