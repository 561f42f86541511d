//! The `render` binary draws a rollout and a learned type map, and rejects bad input.

use std::process::Command;

fn tmp(name: &str) -> std::path::PathBuf {
    std::env::temp_dir().join(format!("sim-render-{}-{name}", std::process::id()))
}

#[test]
fn render_writes_both_maps_and_one_body_per_primitive() {
    let csv = tmp("types.csv");
    std::fs::write(&csv, "x,y,type\n0,0,1\n1,0,2\n7,7,0\n").unwrap();
    let out = tmp("rollout.svg");
    let status = Command::new(env!("CARGO_BIN_EXE_render"))
        .args(["--steps", "5", "--actions", "7,8", "--learned-types"])
        .arg(&csv)
        .arg("--out")
        .arg(&out)
        .status()
        .unwrap();
    assert!(status.success());
    let svg = std::fs::read_to_string(&out).unwrap();
    assert!(svg.contains("learned types") && svg.contains("true terrain"));
    // Two 64-cell maps, plus goal/hazard marks.
    assert!(svg.matches("<rect").count() >= 128, "cells missing");
    // Six bodies (start + 5 primitives) with 9 points each, and the centre-of-mass path.
    let thick = svg.matches("stroke-width=\"3\"").count();
    assert_eq!(thick, 6, "one body per primitive expected");
    std::fs::remove_file(&out).ok();

    std::fs::write(&csv, "0,0\n").unwrap();
    let bad = Command::new(env!("CARGO_BIN_EXE_render"))
        .arg("--learned-types")
        .arg(&csv)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("expected x,y,type"));
    std::fs::remove_file(&csv).ok();
}
