//! `snakectl render` against a real snake cluster (a learner and a sim worker with
//! `--env snake` on 127.0.0.1): the SVG and the 64-cell CSV of the policy the learner serves,
//! and clear failures for a wrong sim config and for a fleet with no learner.

use crate::common;

use agents::envs::snake::SnakeGrid;
use common::Cluster;
use deploy::cmd::learned_cells;
use keyexprs::runtime::ChildProc;
use keyexprs::{Policy, Role};
use sim::config::SimConfig;
use sim::render::{agreement, parse_cells_csv};
use sim::terrain::Terrain;
use std::time::{Duration, Instant};

/// Waits (bounded) for `child` to fail and returns its stderr.
fn failure(c: &Cluster, child: &mut ChildProc, limit: Duration) -> String {
    let status = child.wait_or_kill(limit);
    let log = std::fs::read_to_string(c.dir.join(format!("{}.log", child.name))).unwrap();
    assert!(
        status.is_some_and(|s| !s.success()),
        "{} did not fail within {limit:?} ({status:?}): {log}",
        child.name
    );
    log
}

/// The latest policy once two reads 500 ms apart agree on the version (bounded).
async fn settled_policy(c: &Cluster, limit: Duration) -> Policy {
    let deadline = Instant::now() + limit;
    let mut last = c.wait_policy(limit, |_| true).await;
    loop {
        tokio::time::sleep(Duration::from_millis(500)).await;
        let now = c.wait_policy(limit, |_| true).await;
        if now.version == last.version {
            return now;
        }
        assert!(Instant::now() < deadline, "the policy kept changing");
        last = now;
    }
}

#[tokio::test(flavor = "multi_thread")]
async fn render_draws_the_live_learners_type_map_and_refuses_a_wrong_env_or_no_learner() {
    let c = Cluster::new("render").await;
    let mut learner = c.learner("learner", &["--env", "snake"]);
    c.wait_alive(Role::Learner, "learner", Duration::from_secs(10))
        .await;
    let mut worker = c.worker("w0", 0, "2000", &["--env", "snake"]);
    c.wait_policy(Duration::from_secs(20), |p| p.version > 0)
        .await;
    // --watch redraws on every newer policy while the worker feeds the learner.
    let watch_svg = c.path("watch.svg");
    let mut watch = c.spawn(
        "render-watch",
        &["render"],
        &["--out", &watch_svg, "--json", "--watch"],
    );
    let versions = |text: &str| -> Vec<u64> {
        let v = |l: &str| serde_json::from_str::<serde_json::Value>(l).unwrap()["version"].as_u64();
        text.lines().filter_map(v).collect()
    };
    let deadline = Instant::now() + Duration::from_secs(15);
    while versions(&std::fs::read_to_string(c.dir.join("render-watch.out")).unwrap()).len() < 3 {
        assert!(
            Instant::now() < deadline,
            "--watch drew fewer than 3 policies"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    watch.terminate();
    c.finished_plain(&mut watch, Duration::from_secs(10));
    let drawn = versions(&std::fs::read_to_string(c.dir.join("render-watch.out")).unwrap());
    assert!(drawn.windows(2).all(|w| w[0] < w[1]), "{drawn:?}");
    assert!(std::path::Path::new(&watch_svg).exists());

    // Without new transitions the learner publishes nothing new, so the policy the test
    // reads afterwards is the one snakectl draws.
    c.summary(&mut worker);
    let served = settled_policy(&c, Duration::from_secs(10)).await;

    let svg = c.dir.join("maps").join("types.svg");
    let svg_arg = svg.display().to_string();
    let mut render = c.spawn("render", &["render"], &["--out", &svg_arg, "--json"]);
    c.finished_plain(&mut render, Duration::from_secs(20));
    let out = std::fs::read_to_string(c.dir.join("render.out")).unwrap();
    let drawn: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(drawn["version"], served.version, "{out}");
    assert!(served.version > 0);
    assert_eq!(drawn["n_types"], served.n_types);
    assert_eq!(drawn["cells"], 64);
    let text = std::fs::read_to_string(&svg).unwrap();
    assert!(text.starts_with("<svg") && text.contains(&format!("policy v{}", served.version)));
    let csv = std::fs::read_to_string(svg.with_extension("csv")).unwrap();
    assert_eq!(
        csv.lines().count(),
        1 + 64,
        "a header and one line per cell"
    );
    let cells = parse_cells_csv(&csv, 8, 8).unwrap();
    assert_eq!(cells, learned_cells(&SnakeGrid { nx: 8, ny: 8 }, &served));
    assert_eq!(drawn["known_cells"], cells.iter().flatten().count());
    let terrain = Terrain::from_config(&SimConfig::default().terrain).unwrap();
    match agreement(&terrain, &cells) {
        Some(a) => {
            // serde_json's default float parser may land one ulp off: compare to 1e-12.
            let close = |key: &str, want: f64| {
                let got = drawn[key].as_f64().unwrap_or(f64::NAN);
                assert!((got - want).abs() < 1e-12, "{key}: {got} vs {want}");
            };
            close("matched", a.matched);
            close("ari", a.ari);
        }
        None => assert!(drawn["matched"].is_null() && drawn["ari"].is_null()),
    }

    // A sim config with another task is another environment: refused, nothing drawn.
    let other = c.dir.join("other.json");
    std::fs::write(&other, r#"{"mdp": {"step_reward": -0.02}}"#).unwrap();
    let other_svg = c.path("other.svg");
    let mut wrong = c.spawn(
        "render-wrong-env",
        &["render"],
        &[
            "--out",
            &other_svg,
            "--sim-config",
            &other.display().to_string(),
        ],
    );
    let log = failure(&c, &mut wrong, Duration::from_secs(20));
    assert!(log.contains("env hash mismatch"), "{log}");
    assert!(!std::path::Path::new(&other_svg).exists());

    // No learner: the query times out with a message naming the key.
    c.summary(&mut learner);
    let mut none = c.spawn(
        "render-no-learner",
        &["render"],
        &["--out", &other_svg, "--timeout-ms", "1000"],
    );
    let log = failure(&c, &mut none, Duration::from_secs(20));
    assert!(
        log.contains("no learner answered snake/render/v1/policy/latest within 1000 ms"),
        "{log}"
    );
}
