//! Test-only fault switches: ways to break the learner on purpose, so that a test can show
//! that what guards against the fault notices it. They exist only with the `fault-switches`
//! feature, which the tests turn on (the learner's dev-dependency on itself) and a
//! plain `cargo build` does not: without it [`FaultSwitch::armed`] is always false, and
//! `.ci/run` checks that the released `snakectl` does not hold the switch variable's name.

/// A way to break the learner, armed by naming it in the `SNAKE_FAULT_SWITCHES` environment
/// variable (comma-separated).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FaultSwitch {
    /// `planner_panic`: the policy-maker thread panics on its first request.
    PlannerPanic,
}

impl FaultSwitch {
    /// Whether this switch is armed in this process.
    #[cfg(feature = "fault-switches")]
    pub fn armed(self) -> bool {
        let name = match self {
            FaultSwitch::PlannerPanic => "planner_panic",
        };
        std::env::var("SNAKE_FAULT_SWITCHES").is_ok_and(|v| v.split(',').any(|s| s == name))
    }

    /// Whether this switch is armed in this process: never, in a build without the
    /// `fault-switches` feature.
    #[cfg(not(feature = "fault-switches"))]
    pub fn armed(self) -> bool {
        false
    }
}
