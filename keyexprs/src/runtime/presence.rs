//! Which learners are up, from their liveliness tokens on `alive/learner/*`. Workers and the
//! robot bridge use it to resend what is unacknowledged when a learner (re)appears.

use crate::{FleetKeys, Role};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;
use zenoh::pubsub::Subscriber;
use zenoh::sample::SampleKind;
use zenoh::Session;

/// Counts of learner tokens, updated by a liveliness subscriber.
#[derive(Debug, Clone, Default)]
pub struct LearnerPresence {
    seen: Arc<AtomicU64>,
    alive: Arc<AtomicU64>,
}

impl LearnerPresence {
    /// Starts watching (with history, so learners already up count at once). Keep the
    /// returned subscriber alive as long as the counts are read.
    pub async fn watch(
        session: &Session,
        keys: &FleetKeys,
    ) -> zenoh::Result<(Self, Subscriber<()>)> {
        let presence = LearnerPresence::default();
        let (seen, alive) = (presence.seen.clone(), presence.alive.clone());
        let subscriber = session
            .liveliness()
            .declare_subscriber(keys.alive_role(Role::Learner))
            .history(true)
            .callback(move |s| match s.kind() {
                SampleKind::Put => {
                    alive.fetch_add(1, Ordering::AcqRel);
                    seen.fetch_add(1, Ordering::AcqRel);
                }
                SampleKind::Delete => {
                    let _ = alive.fetch_update(Ordering::AcqRel, Ordering::Acquire, |n| {
                        Some(n.saturating_sub(1))
                    });
                }
            })
            .await?;
        Ok((presence, subscriber))
    }

    /// How many learner tokens have appeared so far: a change means a learner (re)joined.
    pub fn appearances(&self) -> u64 {
        self.seen.load(Ordering::Acquire)
    }

    /// Whether any learner is up now.
    pub fn any_alive(&self) -> bool {
        self.alive.load(Ordering::Acquire) > 0
    }

    /// How long what is unacknowledged must have waited before it is resent: `None` while no
    /// learner is up; zero when a learner (re)appeared since the last call (`seen` holds the
    /// [`Self::appearances`] of that call); `resend_after` otherwise.
    pub fn resend_delay(&self, seen: &mut u64, resend_after: Duration) -> Option<Duration> {
        let now_seen = self.appearances();
        let after = if now_seen != *seen {
            *seen = now_seen;
            Duration::ZERO
        } else {
            resend_after
        };
        self.any_alive().then_some(after)
    }
}
