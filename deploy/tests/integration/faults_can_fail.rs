//! Each figure of the fault suite can fail: with a test-only fault switch that breaks one
//! guarantee (`keyexprs::fault_armed!`, in the learner and the bridge that this
//! test's `snakectl` is built with), a bounded run of the fault kind that exercises it must
//! report that figure above zero and FAIL. Without the switch the same kinds pass
//! (`tests/faults.rs` runs every kind).

use crate::common;

use std::time::Duration;
/// One broken guarantee: the switch, the fault kinds that expose it, and the figure that
/// must then be above zero.
struct Broken {
    switch: &'static str,
    kinds: &'static str,
    duration_s: &'static str,
    figure: &'static str,
}

const BROKEN: [Broken; 4] = [
    // The learner folds an exact replay again: counted twice.
    Broken {
        switch: "dedup_off",
        kinds: "flood",
        duration_s: "1",
        figure: "counted_twice",
    },
    // The learner acknowledges before it writes (and writes every tenth round): a kill
    // loses what it acknowledged.
    Broken {
        switch: "ack_before_durable",
        kinds: "kill_learner",
        duration_s: "8",
        figure: "acked_lost",
    },
    // The restarted bridge deletes its journal: what the robot made while cut off is lost.
    Broken {
        switch: "journal_delete_on_open",
        kinds: "kill_bridge_cut",
        duration_s: "1",
        figure: "real_lost",
    },
    // The restarted bridge forgets its e-stop latch: it moves while latched.
    Broken {
        switch: "estop_latch_ignored",
        kinds: "estop_across_restart",
        duration_s: "1",
        figure: "estop_violations",
    },
];

#[test]
fn each_broken_guarantee_makes_the_suite_fail_on_its_own_figure() {
    let root = std::env::temp_dir().join(format!("faults-can-fail-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    for b in BROKEN {
        let dir = root.join(b.switch);
        let args = [
            "--kinds",
            b.kinds,
            "--duration",
            b.duration_s,
            "--seed",
            "2",
        ];
        let env = [("SNAKE_FAULT_SWITCHES", b.switch)];
        let (status, out, r) = common::fault_suite(&dir, &args, &env, Duration::from_secs(240));
        println!("{}: {} = {}", b.switch, b.figure, r[b.figure]);
        assert!(
            r[b.figure].as_u64().is_some_and(|n| n > 0),
            "{} left {} at zero: {out}",
            b.switch,
            b.figure
        );
        assert_eq!(r["pass"], false, "{}: {out}", b.switch);
        assert!(
            status.is_some_and(|s| !s.success()),
            "{}: the suite exited 0: {out}",
            b.switch
        );
    }
    std::fs::remove_dir_all(&root).unwrap();
}
