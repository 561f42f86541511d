//! The Zenoh runtime every snake-rl process shares (the `runtime` feature, on by default):
//! opening a session from the common options ([`ZenohArgs`]), logging, the learner's
//! presence, the latest-policy query, the stop signal, the stats publisher, and the
//! exactly-once [`BatchSender`] of both actors.

mod latest;
mod logging;
mod presence;
mod sender;
mod session;
mod stats;
mod stop;

pub use latest::{fetch_latest_policy, newest_policy};
pub use logging::init_logging;
pub use presence::LearnerPresence;
pub use sender::{BatchSender, ResendStore, SendError, SenderConfig, SenderCounters};
pub use session::{Mode, ZenohArgs};
pub use stats::publish_stats;
pub use stop::wait_for_stop;
