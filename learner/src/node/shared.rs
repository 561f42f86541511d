//! What the learner's threads share: the latest policy (for `policy/latest`), the figures
//! the ingest thread reports, and whether the policy maker is alive and idle.

use agents::learners::AnyLearner;
use std::sync::atomic::{AtomicBool, AtomicU64};
use std::sync::{Mutex, RwLock};
use std::time::{Duration, Instant};
use zenoh::bytes::ZBytes;

/// The latest policy, encoded both ways for `policy/latest`.
#[derive(Clone)]
pub(super) struct LatestPolicy {
    pub(super) postcard: ZBytes,
    pub(super) json: ZBytes,
}

/// State shared by the threads.
pub(super) struct Shared {
    pub(super) latest: RwLock<Option<LatestPolicy>>,
    pub(super) version: AtomicU64,
    pub(super) known_fraction_bits: AtomicU64,
    pub(super) n_types: AtomicU64,
    pub(super) maker_idle: AtomicBool,
    /// Whether the policy-maker (planner) thread runs.
    pub(super) planner_alive: AtomicBool,
    /// When the last policy was made, and how long its update and plan took.
    pub(super) last_plan: Mutex<Option<(Instant, Duration)>>,
    /// The agent behind the latest policy, kept only when checkpointing.
    pub(super) agent: Mutex<Option<AnyLearner>>,
}

impl Shared {
    /// Nothing published yet; the next version is `last_version + 1`.
    pub(super) fn new(last_version: u64) -> Self {
        Shared {
            latest: RwLock::new(None),
            version: AtomicU64::new(last_version),
            known_fraction_bits: AtomicU64::new(0),
            n_types: AtomicU64::new(0),
            maker_idle: AtomicBool::new(true),
            planner_alive: AtomicBool::new(false),
            last_plan: Mutex::new(None),
            agent: Mutex::new(None),
        }
    }
}
