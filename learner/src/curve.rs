//! The learning curve (`learner --curve DIR`): one CSV row per stats period and an SVG plot of
//! the mean discounted return versus samples, the known fraction and the number of types,
//! for sim and real.
//!
//! The return is what the actors measure: each sim worker and robot bridge publishes the
//! mean discounted return `sum_t gamma^t r_t` of its recent episodes in its stats; a row
//! holds the episode-weighted mean over the sim workers and over the robots seen so far
//! (empty while none has finished an episode). The CSV is appended and flushed row by row
//! (a crash leaves every row written so far); the SVG is rewritten atomically every
//! [`PLOT_EVERY`] and at shutdown.

use agents::experiment::{draw_legend, labelled_line};
use atomic_write_file::AtomicWriteFile;
use keyexprs::runtime::{watch_stats, NodeStats};
use keyexprs::{FleetKeys, LearnerStats, Role};
use plotters::prelude::*;
use std::collections::HashMap;
use std::fs::{self, File};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// The CSV's file name in the curve directory.
pub const CSV_NAME: &str = "curve.csv";
/// The plot's file name in the curve directory.
pub const SVG_NAME: &str = "curve.svg";
/// How often the plot is redrawn.
pub const PLOT_EVERY: Duration = Duration::from_secs(5);
/// The CSV header.
pub const CSV_HEADER: &str = "t_s,policy_version,sim_samples,real_samples,known_fraction,n_types,sim_return,real_return,sim_episodes,real_episodes";

/// One row of the curve.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct CurvePoint {
    /// Seconds since the learner started.
    pub t_s: f64,
    /// The policy version.
    pub policy_version: u64,
    /// Sim transitions in the counts.
    pub sim_samples: u64,
    /// Real transitions in the counts.
    pub real_samples: u64,
    /// Mean known-ness of the policy.
    pub known_fraction: f64,
    /// Types in the model.
    pub n_types: u32,
    /// Episode-weighted mean return over sim workers, if any finished an episode.
    pub sim_return: Option<f64>,
    /// The same over robot bridges.
    pub real_return: Option<f64>,
    /// Episodes behind `sim_return`.
    pub sim_episodes: u64,
    /// Episodes behind `real_return`.
    pub real_episodes: u64,
}

impl CurvePoint {
    /// The row for the learner's `stats` and the actors' latest `returns`.
    pub fn of(stats: &LearnerStats, returns: &Returns) -> CurvePoint {
        let (sim_return, sim_episodes) = weighted_return(returns, Role::Sim);
        let (real_return, real_episodes) = weighted_return(returns, Role::Robot);
        CurvePoint {
            t_s: stats.uptime_s,
            policy_version: stats.policy_version,
            sim_samples: stats.sim_transitions,
            real_samples: stats.real_transitions,
            known_fraction: stats.known_fraction,
            n_types: stats.n_types,
            sim_return,
            real_return,
            sim_episodes,
            real_episodes,
        }
    }
}

/// `(mean return, episodes)` of every actor, by `(role, id)`.
pub type Returns = HashMap<(Role, String), (f64, u64)>;

/// The curve writer of one learner.
pub struct Curve {
    dir: PathBuf,
    csv: Mutex<BufWriter<File>>,
    points: Mutex<Vec<CurvePoint>>,
    returns: Arc<Mutex<Returns>>,
    plotted: Mutex<Instant>,
    _stats: zenoh::pubsub::Subscriber<()>,
}

impl Curve {
    /// Creates `dir`, writes the CSV header and subscribes to the actors' stats.
    pub async fn start(
        session: &zenoh::Session,
        keys: &FleetKeys,
        dir: &Path,
    ) -> anyhow::Result<Self> {
        fs::create_dir_all(dir)?;
        let mut csv = BufWriter::new(File::create(dir.join(CSV_NAME))?);
        writeln!(csv, "{CSV_HEADER}")?;
        csv.flush()?;
        let returns: Arc<Mutex<Returns>> = Arc::default();
        let stats = {
            let returns = returns.clone();
            watch_stats(session, keys, move |role, id, stats| {
                let worker = match stats {
                    Some(NodeStats::Sim(w)) => w,
                    Some(NodeStats::Robot(b)) => b.worker,
                    _ => return,
                };
                returns
                    .lock()
                    .unwrap_or_else(|e| e.into_inner())
                    .insert((role, id.to_owned()), (worker.mean_return, worker.episodes));
            })
            .await
            .map_err(anyhow::Error::from_boxed)?
        };
        Ok(Curve {
            dir: dir.to_owned(),
            csv: Mutex::new(csv),
            points: Mutex::new(Vec::new()),
            returns,
            plotted: Mutex::new(Instant::now()),
            _stats: stats,
        })
    }

    /// Appends the row for `stats`; redraws the plot every [`PLOT_EVERY`].
    pub fn record(&self, stats: &LearnerStats) -> anyhow::Result<()> {
        let returns = self
            .returns
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .clone();
        let p = CurvePoint::of(stats, &returns);
        {
            let mut csv = self.csv.lock().unwrap_or_else(|e| e.into_inner());
            writeln!(csv, "{}", csv_row(&p))?;
            csv.flush()?;
        }
        self.points
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .push(p);
        let mut plotted = self.plotted.lock().unwrap_or_else(|e| e.into_inner());
        if plotted.elapsed() >= PLOT_EVERY {
            *plotted = Instant::now();
            self.plot()?;
        }
        Ok(())
    }

    /// Draws the plot now (at shutdown).
    pub fn plot(&self) -> anyhow::Result<()> {
        let points = self
            .points
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .clone();
        let svg = render_svg(&points)?;
        let path = self.dir.join(SVG_NAME);
        let mut f = AtomicWriteFile::open(&path)?;
        f.write_all(svg.as_bytes())?;
        f.commit()?;
        Ok(())
    }
}

/// The episode-weighted mean of the actors of `role` that finished an episode.
fn weighted_return(returns: &Returns, role: Role) -> (Option<f64>, u64) {
    let (sum, n) = returns
        .iter()
        .filter(|((r, _), (_, episodes))| *r == role && *episodes > 0)
        .fold((0.0, 0u64), |(s, n), (_, &(ret, ep))| {
            (s + ret * ep as f64, n + ep)
        });
    ((n > 0).then(|| sum / n as f64), n)
}

fn csv_row(p: &CurvePoint) -> String {
    let opt = |v: Option<f64>| v.map(|x| format!("{x:.6}")).unwrap_or_default();
    format!(
        "{:.3},{},{},{},{:.6},{},{},{},{},{}",
        p.t_s,
        p.policy_version,
        p.sim_samples,
        p.real_samples,
        p.known_fraction,
        p.n_types,
        opt(p.sim_return),
        opt(p.real_return),
        p.sim_episodes,
        p.real_episodes
    )
}

/// One curve of a panel: its legend, colour and points.
type Series = (&'static str, RGBColor, Vec<(f64, f64)>);

/// Three panels over total samples: return (sim, real), known fraction, number of types.
pub fn render_svg(points: &[CurvePoint]) -> anyhow::Result<String> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (900, 900)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let panels = root.split_evenly((3, 1));
        let x = |p: &CurvePoint| (p.sim_samples + p.real_samples) as f64;
        let x_max = points.iter().map(x).fold(1.0, f64::max);
        let returns: Vec<f64> = points
            .iter()
            .flat_map(|p| p.sim_return.into_iter().chain(p.real_return))
            .collect();
        let (lo, hi) = returns
            .iter()
            .fold((0.0f64, 0.0f64), |(lo, hi), &r| (lo.min(r), hi.max(r)));
        let pad = ((hi - lo) * 0.05).max(1e-3);
        let panel_specs: [(&str, f64, f64); 3] = [
            ("mean discounted return", lo - pad, hi + pad),
            ("known fraction", 0.0, 1.0),
            (
                "types",
                0.0,
                points.iter().map(|p| p.n_types as f64).fold(1.0, f64::max) + 1.0,
            ),
        ];
        for (i, (area, (label, y0, y1))) in panels.iter().zip(panel_specs).enumerate() {
            let mut chart = ChartBuilder::on(area)
                .margin(12)
                .x_label_area_size(35)
                .y_label_area_size(60)
                .build_cartesian_2d(0.0..x_max, y0..y1)
                .map_err(plot_err)?;
            chart
                .configure_mesh()
                .x_desc("samples (sim + real)")
                .y_desc(label)
                .draw()
                .map_err(plot_err)?;
            let series: Vec<Series> = match i {
                0 => vec![
                    (
                        "sim",
                        BLUE,
                        points
                            .iter()
                            .filter_map(|p| Some((x(p), p.sim_return?)))
                            .collect(),
                    ),
                    (
                        "real",
                        RED,
                        points
                            .iter()
                            .filter_map(|p| Some((x(p), p.real_return?)))
                            .collect(),
                    ),
                ],
                1 => vec![(
                    "known",
                    BLACK,
                    points.iter().map(|p| (x(p), p.known_fraction)).collect(),
                )],
                _ => vec![(
                    "types",
                    BLACK,
                    points.iter().map(|p| (x(p), p.n_types as f64)).collect(),
                )],
            };
            for (name, colour, pts) in series {
                labelled_line(&mut chart, pts, name, colour).map_err(plot_err)?;
            }
            draw_legend(&mut chart).map_err(plot_err)?;
        }
        root.present().map_err(plot_err)?;
    }
    Ok(svg)
}

fn plot_err<E: std::fmt::Display>(e: E) -> anyhow::Error {
    anyhow::anyhow!("plotting the learning curve: {e}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn returns_are_episode_weighted_per_source() {
        let mut r = Returns::new();
        r.insert((Role::Sim, "a".into()), (1.0, 1));
        r.insert((Role::Sim, "b".into()), (4.0, 3));
        r.insert((Role::Sim, "fresh".into()), (0.0, 0));
        r.insert((Role::Robot, "pi".into()), (-2.0, 2));
        assert_eq!(weighted_return(&r, Role::Sim), (Some(13.0 / 4.0), 4));
        assert_eq!(weighted_return(&r, Role::Robot), (Some(-2.0), 2));
        assert_eq!(weighted_return(&r, Role::Learner), (None, 0));
    }

    #[test]
    fn the_plot_has_three_panels_and_both_sources() {
        let pts: Vec<CurvePoint> = (0..20)
            .map(|i| CurvePoint {
                t_s: i as f64,
                policy_version: i,
                sim_samples: 100 * i,
                real_samples: 5 * i,
                known_fraction: i as f64 / 20.0,
                n_types: 1 + (i / 7) as u32,
                sim_return: Some(i as f64 * 0.1),
                real_return: (i > 5).then_some(0.05 * i as f64),
                sim_episodes: i,
                real_episodes: i / 2,
            })
            .collect();
        let svg = render_svg(&pts).unwrap();
        for text in [
            "mean discounted return",
            "known fraction",
            "types",
            "sim",
            "real",
        ] {
            assert!(svg.contains(text), "{text} missing");
        }
        let wide = svg
            .lines()
            .filter(|l| l.contains("<polyline") && l.contains("stroke-width=\"2\""))
            .count();
        assert_eq!(wide, 8, "4 curves and their 4 legend marks");
        assert_eq!(csv_row(&pts[3]), "3.000,3,300,15,0.150000,1,0.300000,,3,1");
        assert_eq!(
            CSV_HEADER.split(',').count(),
            csv_row(&pts[3]).split(',').count()
        );
    }
}
