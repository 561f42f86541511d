//! The Zenoh runtime every snake-rl process shares (the `runtime` feature, on by default):
//! opening a session from the common options ([`ZenohArgs`]), logging, the learner's
//! presence, one node per id ([`claim_id`]), the latest-policy query, the stop signal, the
//! stats publisher and watcher, the exactly-once [`BatchSender`] of both actors, the exit on
//! a panic of any thread ([`exit_on_panic`]), the test-only fault switches
//! ([`crate::fault_armed!`]), and the child processes and free ports of the CLI, the benchmarks and
//! the tests ([`ChildProc`], [`free_port`]).

mod children;
mod claim;
mod fault_switch;
mod latest;
mod logging;
mod panic;
mod presence;
mod sender;
mod session;
mod stats;
mod stop;

pub use children::{free_port, last_json_line, ChildProc};
pub use claim::{claim_id, ID_CLAIM_GRACE};
pub use latest::{fetch_latest_policy, newest_policy};
pub use logging::{init_logging, LogBudget};
pub use panic::{exit_on_panic, EXIT_PANIC};
pub use presence::LearnerPresence;
pub use sender::{BatchSender, HeldBatch, ResendStore, SendError, SenderConfig, SenderCounters};
pub use session::{Mode, ZenohArgs, MAX_MESSAGE_BYTES, NODE_BLOCK_WAIT_US};
pub use stats::{publish_stats, watch_stats, NodeStats};
pub use stop::{print_summary, wait_for_stop};
