//! `snake-fig`'s curves: every evaluation of every run as CSV, and the median over seeds of
//! each learner as SVG (one row per layout: type-map ARI, model error, policy gap over
//! the reference policy's advantage over the random one, `V°(start) - V^rand(start)`).

use agents::experiment::{draw_legend, labelled_line, median};
use plotters::prelude::*;
use sim::config::SimConfig;
use sim::render::write_atomically;
use sim::type_map::{SnakeLearner, TypeMapRun};
use std::fmt::Write as _;
use std::path::Path;

/// One row per evaluation of every run.
pub fn csv(runs: &[TypeMapRun]) -> String {
    let mut out = String::from(
        "layout,learner,seed,samples,cells_seen,types,ari,agreement,model_error,policy_gap,reference_value,random_value\n",
    );
    for r in runs {
        for i in 0..r.eval_samples.len() {
            let (err, gap, v, rand) =
                r.reference
                    .as_ref()
                    .map_or((f64::NAN, f64::NAN, f64::NAN, f64::NAN), |t| {
                        (
                            t.model_error[i],
                            t.policy_gap[i],
                            t.reference_value,
                            t.random_value,
                        )
                    });
            let _ = writeln!(
                out,
                "{},{},{},{},{},{},{:.4},{:.4},{:.4},{:.5},{:.5},{:.5}",
                r.layout,
                r.learner,
                r.seed,
                r.eval_samples[i],
                r.cells_seen[i],
                r.n_types[i],
                r.ari[i],
                r.agreement[i],
                err,
                gap,
                v,
                rand
            );
        }
    }
    out
}

/// One learner's median curve in a panel: its name, its points and its colour.
type Curve = (String, Vec<(f64, f64)>, RGBColor);

/// The three measures a panel column shows.
const PANELS: [&str; 3] = [
    "type-map ARI",
    "model error (mean L1)",
    "policy gap / (V° - V^rand)",
];

/// The value of panel `p` at evaluation `i` of run `r`.
fn value(r: &TypeMapRun, p: usize, i: usize) -> Option<f64> {
    let t = r.reference.as_ref();
    match p {
        0 => r.ari.get(i).copied(),
        1 => t?.model_error.get(i).copied(),
        _ => t.and_then(|t| {
            Some(t.policy_gap.get(i)? / (t.reference_value - t.random_value).max(1e-9))
        }),
    }
}

/// Draws the median curves of every learner, one row of panels per layout.
pub fn draw(
    path: &Path,
    maps: &[(String, SimConfig)],
    learners: &[SnakeLearner],
    runs: &[TypeMapRun],
) -> anyhow::Result<()> {
    let mut svg = String::new();
    {
        let root =
            SVGBackend::with_string(&mut svg, (1500, 380 * maps.len() as u32)).into_drawing_area();
        root.fill(&WHITE)?;
        let rows = root.split_evenly((maps.len(), PANELS.len()));
        let colours = [RED, BLUE, GREEN, BLACK];
        for (cell, area) in rows.iter().enumerate() {
            let (layout, p) = (&maps[cell / PANELS.len()].0, cell % PANELS.len());
            // Rmax has no types, so it has no type map to score.
            let curves: Vec<Curve> = learners
                .iter()
                .zip(colours)
                .filter(|&(&l, _)| p != 0 || l != SnakeLearner::Rmax)
                .map(|(l, colour)| {
                    let group: Vec<&TypeMapRun> = runs
                        .iter()
                        .filter(|r| &r.layout == layout && r.learner == l.name())
                        .collect();
                    let evals = group.first().map_or(&[][..], |r| &r.eval_samples[..]);
                    let pts = evals
                        .iter()
                        .enumerate()
                        .filter_map(|(i, &s)| {
                            let xs: Vec<f64> =
                                group.iter().filter_map(|r| value(r, p, i)).collect();
                            (!xs.is_empty()).then(|| (s as f64, median(&xs)))
                        })
                        .collect();
                    (l.name(), pts, colour)
                })
                .collect();
            let x_max = curves
                .iter()
                .flat_map(|(_, c, _)| c.iter().map(|p| p.0))
                .fold(1.0, f64::max);
            let (lo, hi) = curves
                .iter()
                .flat_map(|(_, c, _)| c.iter().map(|p| p.1))
                .fold((0.0f64, 1.0f64), |(lo, hi), y| (lo.min(y), hi.max(y)));
            let mut chart = ChartBuilder::on(area)
                .caption(format!("{layout}: {}", PANELS[p]), ("sans-serif", 18))
                .margin(12)
                .x_label_area_size(36)
                .y_label_area_size(52)
                .build_cartesian_2d(0f64..x_max, lo..hi * 1.05)?;
            chart.configure_mesh().x_desc("samples").draw()?;
            for (name, pts, colour) in curves {
                labelled_line(&mut chart, pts, &name, colour)?;
            }
            draw_legend(&mut chart)?;
        }
        root.present()?;
    }
    write_atomically(path, svg.as_bytes())
}
