//! Test-only fault switches: ways to break a process on purpose, so that a test can show
//! that what guards against the fault notices it. A switch is armed by naming it in the
//! `SNAKE_FAULT_SWITCHES` environment variable (comma-separated). They exist only with the
//! `fault-switches` feature of the crate that calls [`crate::fault_armed!`] (the learner's
//! and the bridge's), which the tests turn on (their dev-dependencies on themselves) and a
//! plain `cargo build` does not: without it the macro is always false, and `.ci/run` checks
//! that the released `snakectl` does not hold the variable's name. A macro, not a function,
//! so that the feature is the caller's: turning it on rebuilds the learner and the bridge,
//! not this crate and the sim crate that depends on it.
//!
//! The switches: `planner_panic` (the learner's policy-maker thread panics on its first
//! request), `startup_fails_at_<step>` (the robot bridge's start-up fails at that step,
//! `robot_bridge::STARTUP_STEPS`), `journal_enospc` (every journal append fails with
//! ENOSPC), `control_panic` (the bridge's control thread panics while the valves are
//! driven) and `courier_panic` (the courier thread panics on its next transition).
//!
//! And one per guarantee the fault suite checks, each of which must make it report FAIL
//! (`deploy/tests/integration/faults_can_fail.rs`): `dedup_off` (the learner folds a
//! duplicate batch into its model again), `ack_before_durable` (the learner acknowledges before it makes
//! what it folded durable, which it does only every tenth round), `journal_delete_on_open`
//! (the bridge deletes its journal's segments when it opens them) and `estop_latch_ignored`
//! (the bridge reads its e-stop latch as never set).

/// Whether fault switch `name` (a `&str`) is armed in this process: never, unless the crate
/// calling it is built with its `fault-switches` feature.
#[macro_export]
macro_rules! fault_armed {
    ($name:expr) => {{
        let name: &str = $name;
        #[cfg(feature = "fault-switches")]
        let armed =
            ::std::env::var("SNAKE_FAULT_SWITCHES").is_ok_and(|v| v.split(',').any(|s| s == name));
        #[cfg(not(feature = "fault-switches"))]
        let armed = {
            let _ = name;
            false
        };
        armed
    }};
}
