//! Fig. 3's reward curves: the cumulative reward per learner, mean and standard deviation
//! over seeds, as `fig3.csv` and `fig3.svg`.

use agents::experiment::{draw_legend, labelled_line, RunTrace};
use agents::learners::LearnerKind;
use plotters::prelude::*;
use std::path::Path;

/// Mean and standard deviation over seeds of the cumulative reward after `step` steps.
fn reward_stats(runs: &[&RunTrace], step: usize) -> (f64, f64) {
    let xs: Vec<f64> = runs.iter().map(|t| t.cumulative_reward[step - 1]).collect();
    let mean = xs.iter().sum::<f64>() / xs.len() as f64;
    let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / xs.len() as f64;
    (mean, var.sqrt())
}

fn csv_steps(steps: usize, every: usize) -> impl Iterator<Item = usize> {
    (every..=steps)
        .step_by(every)
        .chain((!steps.is_multiple_of(every)).then_some(steps))
}

/// Writes the curves as CSV: a row every `every` steps (and the last), a mean and sd column
/// pair per learner.
pub fn write_csv(
    path: &Path,
    kinds: &[LearnerKind],
    groups: &[Vec<&RunTrace>],
    steps: usize,
    every: usize,
) -> std::io::Result<()> {
    let mut out = String::from("step");
    for k in kinds {
        out.push_str(&format!(",{0}_mean,{0}_std", k.name()));
    }
    out.push('\n');
    for step in csv_steps(steps, every) {
        out.push_str(&step.to_string());
        for r in groups {
            let (m, s) = reward_stats(r, step);
            out.push_str(&format!(",{m:.3},{s:.3}"));
        }
        out.push('\n');
    }
    std::fs::write(path, out)
}

/// Draws the curves, each with a band of one sd, as SVG.
pub fn draw_svg(
    path: &Path,
    kinds: &[LearnerKind],
    groups: &[Vec<&RunTrace>],
    steps: usize,
    every: usize,
) -> Result<(), Box<dyn std::error::Error>> {
    let root = SVGBackend::new(path, (900, 560)).into_drawing_area();
    root.fill(&WHITE)?;
    // Per learner: (step, mean, sd) of the cumulative reward.
    type Curve = Vec<(f64, f64, f64)>;
    let series: Vec<(LearnerKind, Curve)> = kinds
        .iter()
        .zip(groups)
        .map(|(&k, runs)| {
            (
                k,
                csv_steps(steps, every)
                    .map(|s| {
                        let (m, sd) = reward_stats(runs, s);
                        (s as f64, m, sd)
                    })
                    .collect(),
            )
        })
        .collect();
    let top = series
        .iter()
        .flat_map(|(_, p)| p.iter().map(|(_, m, s)| m + s))
        .fold(1.0, f64::max);
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "Cumulative reward on the 16x16 grid (mean ± 1 sd over seeds)",
            ("sans-serif", 20),
        )
        .margin(15)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(0f64..steps as f64, 0f64..top * 1.05)?;
    chart
        .configure_mesh()
        .x_desc("samples")
        .y_desc("cumulative reward")
        .draw()?;
    let colours = [RED, BLUE, GREEN];
    for ((kind, pts), colour) in series.iter().zip(colours) {
        let band = colour.mix(0.25);
        for sign in [-1.0, 1.0] {
            chart.draw_series(LineSeries::new(
                pts.iter().map(|&(x, m, s)| (x, (m + sign * s).max(0.0))),
                band,
            ))?;
        }
        let line = pts.iter().map(|&(x, m, _)| (x, m)).collect();
        labelled_line(&mut chart, line, kind.name(), colour)?;
    }
    draw_legend(&mut chart)?;
    root.present()?;
    Ok(())
}
