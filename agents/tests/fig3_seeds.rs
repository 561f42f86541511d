//! `fig3 --first-seed`: a run of seeds `f .. f + n` is the same, seed for seed, as the tail
//! of a run from seed 0, for every learner, on the exploring and the generative runs, and
//! the report says which seeds it used.

use serde_json::Value;
use std::path::Path;
use std::process::Command;

/// Runs the `fig3` binary with `args` into `out` and reads its `fig3.json`.
fn fig3(out: &Path, args: &[&str]) -> Value {
    let status = Command::new(env!("CARGO_BIN_EXE_fig3"))
        .args(args)
        .args(["--steps", "1500", "--threads", "2", "--out"])
        .arg(out)
        .output()
        .expect("fig3 runs");
    assert!(status.status.success(), "fig3 {args:?}: {status:?}");
    serde_json::from_slice(&std::fs::read(out.join("fig3.json")).unwrap()).unwrap()
}

fn per_seed(v: &Value) -> Vec<f64> {
    v["per_seed"]
        .as_array()
        .expect("per-seed values")
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

#[test]
fn a_later_first_seed_repeats_those_seeds() {
    let root = Path::new(env!("CARGO_TARGET_TMPDIR")).join("fig3-seeds");
    let _ = std::fs::remove_dir_all(&root);
    let all = fig3(&root.join("all"), &["--seeds", "3"]);
    let tail = fig3(&root.join("tail"), &["--seeds", "1", "--first-seed", "2"]);
    assert_eq!(
        (all["first_seed"].as_u64(), tail["first_seed"].as_u64()),
        (Some(0), Some(2))
    );
    for learner in ["rmax", "sc_rmax", "ram_rmax_oracle"] {
        for what in ["samples_to_model_precision", "samples_to_policy"] {
            let (a, t) = (
                per_seed(&all["learners"][learner][what]),
                per_seed(&tail["learners"][learner][what]),
            );
            assert_eq!(a.len(), 3);
            assert_eq!(t, [a[2]], "{learner} {what}");
        }
    }
    for allocation in ["uniform", "most_ambiguous"] {
        let (a, t) = (
            per_seed(&all["sc_rmax_generative"][allocation]["samples_to_model_precision"]),
            per_seed(&tail["sc_rmax_generative"][allocation]["samples_to_model_precision"]),
        );
        assert_eq!(t, [a[2]], "generative {allocation}");
    }
    // The oracle's samples differ from seed to seed, so the check above can tell seeds apart.
    let oracle = per_seed(&all["learners"]["ram_rmax_oracle"]["samples_to_model_precision"]);
    assert!(
        oracle[2] != oracle[0] || oracle[2] != oracle[1],
        "{oracle:?}"
    );
    let _ = std::fs::remove_dir_all(&root);
}
