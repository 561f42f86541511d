//! The safety rule: which condition stops the robot, checked on every control tick (and at
//! once when an e-stop arrives). Any state but `Acting` vents both chambers of every link
//! and cuts the running primitive short (no transition is made of a cut primitive).
//!
//! Priority, first match wins: remote e-stop, local e-stop, hardware fault, lost pose, no
//! policy, stale policy, journal full, awaiting reset; otherwise acting.

use keyexprs::SafetyState;
use std::time::Duration;

/// The limits from the bridge config.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SafetyLimits {
    /// Oldest acceptable policy, since the learner issued it (the dead-man permit).
    pub policy_max_age: Duration,
    /// Oldest acceptable pose.
    pub pose_timeout: Duration,
}

/// What the tick knows.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SafetyInputs {
    /// The `cmd/estop` key engaged it.
    pub estop_remote: bool,
    /// SIGUSR1 or the e-stop file engaged it.
    pub estop_local: bool,
    /// The latch holds an e-stop not yet released (from this process or one before it).
    pub estop_latched: bool,
    /// The hardware failed (latched).
    pub hardware_fault: bool,
    /// Age of the last pose (`None`: never had one).
    pub pose_age: Option<Duration>,
    /// Age of the held policy since the learner issued it (`None`: never had one).
    pub policy_age: Option<Duration>,
    /// The journal cannot take another record.
    pub journal_full: bool,
    /// A goal was reached and the robot has not been put back yet.
    pub awaiting_reset: bool,
}

/// The state these inputs call for.
pub fn assess(i: &SafetyInputs, limits: &SafetyLimits) -> SafetyState {
    if i.estop_remote {
        SafetyState::EstopRemote
    } else if i.estop_local {
        SafetyState::EstopLocal
    } else if i.estop_latched {
        SafetyState::EstopLatched
    } else if i.hardware_fault {
        SafetyState::HardwareFault
    } else if i.pose_age.is_none_or(|a| a > limits.pose_timeout) {
        SafetyState::LostPose
    } else if i.policy_age.is_none() {
        SafetyState::NoPolicy
    } else if i.policy_age.is_some_and(|a| a > limits.policy_max_age) {
        SafetyState::StalePolicy
    } else if i.journal_full {
        SafetyState::JournalFull
    } else if i.awaiting_reset {
        SafetyState::AwaitingReset
    } else {
        SafetyState::Acting
    }
}

/// Counts state changes: safe stops (leaving `Acting`) and e-stops engaged.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SafetyTracker {
    pub state: SafetyState,
    /// Transitions from `Acting` to any other state.
    pub safe_stops: u64,
    /// Transitions into an e-stop state.
    pub estops: u64,
    /// Times the journal bound stopped the robot.
    pub journal_full_stops: u64,
}

impl Default for SafetyTracker {
    fn default() -> Self {
        SafetyTracker {
            state: SafetyState::NoPolicy,
            safe_stops: 0,
            estops: 0,
            journal_full_stops: 0,
        }
    }
}

impl SafetyTracker {
    /// Moves to `next`, counting; returns whether the state changed.
    pub fn enter(&mut self, next: SafetyState) -> bool {
        if next == self.state {
            return false;
        }
        if self.state == SafetyState::Acting {
            self.safe_stops += 1;
        }
        if next.is_estop() && !self.state.is_estop() {
            self.estops += 1;
        }
        if next == SafetyState::JournalFull {
            self.journal_full_stops += 1;
        }
        tracing::info!(from = ?self.state, to = ?next, "safety state");
        self.state = next;
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const LIMITS: SafetyLimits = SafetyLimits {
        policy_max_age: Duration::from_secs(5),
        pose_timeout: Duration::from_millis(200),
    };

    fn fine() -> SafetyInputs {
        SafetyInputs {
            pose_age: Some(Duration::from_millis(10)),
            policy_age: Some(Duration::from_secs(1)),
            ..SafetyInputs::default()
        }
    }

    #[test]
    fn each_condition_stops_and_estop_wins() {
        assert_eq!(assess(&fine(), &LIMITS), SafetyState::Acting);
        let cases = [
            (
                SafetyInputs {
                    pose_age: Some(Duration::from_millis(201)),
                    ..fine()
                },
                SafetyState::LostPose,
            ),
            (
                SafetyInputs {
                    pose_age: None,
                    ..fine()
                },
                SafetyState::LostPose,
            ),
            (
                SafetyInputs {
                    policy_age: None,
                    ..fine()
                },
                SafetyState::NoPolicy,
            ),
            (
                SafetyInputs {
                    policy_age: Some(Duration::from_secs(6)),
                    ..fine()
                },
                SafetyState::StalePolicy,
            ),
            (
                SafetyInputs {
                    journal_full: true,
                    ..fine()
                },
                SafetyState::JournalFull,
            ),
            (
                SafetyInputs {
                    awaiting_reset: true,
                    ..fine()
                },
                SafetyState::AwaitingReset,
            ),
            (
                SafetyInputs {
                    hardware_fault: true,
                    ..fine()
                },
                SafetyState::HardwareFault,
            ),
            (
                SafetyInputs {
                    estop_local: true,
                    pose_age: None,
                    ..fine()
                },
                SafetyState::EstopLocal,
            ),
            (
                SafetyInputs {
                    estop_remote: true,
                    estop_local: true,
                    ..fine()
                },
                SafetyState::EstopRemote,
            ),
            (
                SafetyInputs {
                    estop_latched: true,
                    pose_age: None,
                    policy_age: None,
                    ..fine()
                },
                SafetyState::EstopLatched,
            ),
        ];
        for (i, want) in cases {
            assert_eq!(assess(&i, &LIMITS), want, "{i:?}");
        }
    }

    #[test]
    fn tracker_counts_stops_and_estops() {
        let mut t = SafetyTracker::default();
        t.enter(SafetyState::Acting);
        t.enter(SafetyState::EstopRemote);
        t.enter(SafetyState::EstopLocal);
        t.enter(SafetyState::EstopLatched);
        t.enter(SafetyState::Acting);
        t.enter(SafetyState::JournalFull);
        assert_eq!((t.safe_stops, t.estops, t.journal_full_stops), (2, 1, 1));
    }
}
