//! `snakectl render`: the learned type map of a live learner beside the true terrain map.
//!
//! It queries `policy/latest` (bounded by `--timeout-ms`), checks that the policy is the
//! snake MDP of `--sim-config` (the env-spec hash, the fleet and the state count), gives each
//! cell the majority type over its headings whose known-ness is above 0 (in SC-Rmax a state
//! is known only once its type is identified with confidence, so an unvisited state's prior
//! type never paints a cell), and writes the SVG and the per-cell `x,y,type` CSV beside it
//! atomically. The printed line says how well the map matches the terrain: the fraction of
//! known cells right under the best matching of learned types to terrain types, and the ARI.
//! With `--watch` it redraws on every newer policy until SIGINT/SIGTERM.
//!
//! The env-spec hash covers the grid and the task, not the terrain layout (every layout of a
//! grid shares one spec), so `--sim-config` must be the learner's for the true map to be the
//! one the fleet runs on.
//!
//! With `--recording FILE` it draws the newest policy of an MCAP recording of `snakectl record`
//! instead, with the sim config stored in the recording (no Zenoh, no `--sim-config`).

use agents::envs::snake::SnakeGrid;
use anyhow::bail;
use clap::Args;
use keyexprs::runtime::newest_policy;
use keyexprs::runtime::ZenohArgs;
use keyexprs::{decode, FleetKeys, Policy};
use serde::Serialize;
use sim::config::SimConfig;
use sim::render::{
    agreement, cell_majority, cells_csv, scene_svg, write_atomically, Agreement, Scene,
};
use sim::terrain::Terrain;
use std::path::{Path, PathBuf};
use std::time::Duration;
use tokio::sync::mpsc;

mod from_recording;

/// Options of `snakectl render`.
#[derive(Debug, Clone, Args)]
pub struct RenderArgs {
    /// Zenoh connection.
    #[command(flatten)]
    pub zenoh: ZenohArgs,
    /// The snake sim config the learner runs (JSON) [default: the built-in config].
    #[arg(long, value_name = "FILE")]
    pub sim_config: Option<PathBuf>,
    /// Output SVG; the per-cell CSV is written beside it with the extension `.csv`.
    #[arg(long, default_value = "target/render/types.svg")]
    pub out: PathBuf,
    /// How long to wait for a learner to answer the latest-policy query (ms).
    #[arg(long, default_value_t = 3000)]
    pub timeout_ms: u64,
    /// Keep running and redraw on every newer policy (until SIGINT/SIGTERM).
    #[arg(long)]
    pub watch: bool,
    /// Print one JSON object per drawing instead of a line of text.
    #[arg(long)]
    pub json: bool,
    /// Draw the newest policy of this recording (`snakectl record`) instead of a live
    /// learner's, with the sim config stored in it.
    #[arg(long, value_name = "FILE", conflicts_with_all = ["watch", "sim_config"])]
    pub recording: Option<PathBuf>,
}

/// What one drawing shows.
#[derive(Debug, Clone, Serialize)]
pub struct Rendered {
    /// The SVG written.
    pub svg: PathBuf,
    /// The CSV written.
    pub csv: PathBuf,
    /// The policy version drawn.
    pub version: u64,
    /// Its agent.
    pub agent: String,
    /// How many types the model uses.
    pub n_types: u32,
    /// Cells with a learned type.
    pub known_cells: usize,
    /// All cells.
    pub cells: usize,
    /// Fraction of the known cells matching the terrain under the best type matching
    /// (`None` while no cell is known).
    pub matched: Option<f64>,
    /// Adjusted Rand index of the known cells against the terrain (`None` likewise).
    pub ari: Option<f64>,
}

impl Rendered {
    fn line(&self) -> String {
        let score = match (self.matched, self.ari) {
            (Some(m), Some(a)) => format!(
                "{:.1}% agree with the terrain (best type matching), ARI {a:.3}",
                100.0 * m
            ),
            _ => "no cell has a known type yet".to_owned(),
        };
        format!(
            "wrote {} and {}: policy v{} {}, {} types, {}/{} cells known, {score}",
            self.svg.display(),
            self.csv.display(),
            self.version,
            self.agent,
            self.n_types,
            self.known_cells,
            self.cells,
        )
    }
}

/// The snake MDP the fleet runs, as far as drawing needs it (also `snakectl dashboard`'s map).
pub(crate) struct SnakeTruth {
    cfg: SimConfig,
    terrain: Terrain,
    grid: SnakeGrid,
    env_hash: u64,
}

/// A policy's type map drawn beside the true terrain.
pub(crate) struct Picture {
    /// The SVG document.
    pub svg: String,
    /// The learned type of every cell (`None`: unknown).
    pub cells: Vec<Option<u32>>,
    /// How well it matches the terrain (`None` while no cell is known).
    pub score: Option<Agreement>,
}

impl SnakeTruth {
    /// The MDP of the sim config at `path` (the built-in config without one).
    pub(crate) fn load(path: Option<&Path>) -> anyhow::Result<Self> {
        Self::from_config(SimConfig::load_or_default(path)?)
    }

    /// The MDP of `cfg`.
    pub(crate) fn from_config(cfg: SimConfig) -> anyhow::Result<Self> {
        let terrain = Terrain::from_config(&cfg.terrain)?;
        let spec = cfg.task().spec();
        Ok(SnakeTruth {
            grid: SnakeGrid {
                nx: terrain.nx(),
                ny: terrain.ny(),
            },
            env_hash: spec.fingerprint(),
            cfg,
            terrain,
        })
    }

    /// Refuses a policy of another fleet, environment or size.
    pub(crate) fn check(&self, p: &Policy, fleet: &str) -> anyhow::Result<()> {
        if p.fleet != fleet {
            bail!(
                "policy v{} is of fleet {:?}, not {fleet:?}",
                p.version,
                p.fleet
            );
        }
        if p.env_hash != self.env_hash {
            bail!(
                "env hash mismatch: the learner's policy v{} has env hash {:#018x}, the snake \
                 MDP of this sim config has {:#018x}; pass the learner's --sim-config (and is \
                 it running --env snake?)",
                p.version,
                p.env_hash,
                self.env_hash
            );
        }
        if !p.is_consistent(self.grid.n_states()) {
            bail!(
                "policy v{} is inconsistent: per-state vectors of length {} (types {}) for {} \
                 states, or non-finite values",
                p.version,
                p.actions.len(),
                p.types.len(),
                self.grid.n_states()
            );
        }
        Ok(())
    }

    /// Draws `p` to `out` (and its CSV) and reports what it drew.
    fn draw(&self, p: &Policy, out: &Path) -> anyhow::Result<Rendered> {
        let Picture { svg, cells, score } = self.picture(p, &[])?;
        let csv = out.with_extension("csv");
        write_atomically(out, svg.as_bytes())?;
        write_atomically(&csv, cells_csv(self.grid.nx, &cells).as_bytes())?;
        Ok(Rendered {
            svg: out.to_owned(),
            csv,
            version: p.version,
            agent: p.agent.clone(),
            n_types: p.n_types,
            known_cells: cells.iter().flatten().count(),
            cells: cells.len(),
            matched: score.map(|s| s.matched),
            ari: score.map(|s| s.ari),
        })
    }
}

impl SnakeTruth {
    /// `p`'s learned map beside the true terrain, with `bodies` (centre lines, oldest
    /// first) on the terrain, and its score.
    pub(crate) fn picture(&self, p: &Policy, bodies: &[Vec<[f64; 2]>]) -> anyhow::Result<Picture> {
        let cells = learned_cells(&self.grid, p);
        let score = agreement(&self.terrain, &cells);
        let scene = Scene {
            terrain: &self.terrain,
            mdp: &self.cfg.mdp,
            caption: "true terrain: carpet, sand, smooth, slope".into(),
            bodies,
            learned: Some((
                &cells,
                format!(
                    "learned types: policy v{} ({}, {} types)",
                    p.version, p.agent, p.n_types
                ),
            )),
        };
        let svg = scene_svg(&scene)?;
        Ok(Picture { svg, cells, score })
    }
}

/// Draws the latest policy once (or, with `--watch`, every newer one); returns the last
/// drawing. Errors when no learner answers within the timeout or the policy is not this
/// snake MDP's.
pub(super) async fn run(args: &RenderArgs) -> anyhow::Result<Rendered> {
    if let Some(path) = &args.recording {
        return from_recording::run(args, path);
    }
    let truth = SnakeTruth::load(args.sim_config.as_deref())?;
    let keys = FleetKeys::new(&args.zenoh.fleet)?;
    let session = args.zenoh.open().await.map_err(anyhow::Error::from_boxed)?;
    let (tx, mut rx) = mpsc::unbounded_channel::<Vec<u8>>();
    let _sub = if args.watch {
        let sub_tx = tx.clone();
        Some(
            session
                .declare_subscriber(keys.policy())
                .callback(move |s| {
                    let _ = sub_tx.send(s.payload().to_bytes().into_owned());
                })
                .await
                .map_err(anyhow::Error::from_boxed)?,
        )
    } else {
        None
    };
    let timeout = Duration::from_millis(args.timeout_ms);
    let latest = newest_policy(&session, &keys, timeout)
        .await
        .map_err(anyhow::Error::from_boxed)?;
    let Some(first) = latest else {
        bail!(
            "no learner answered {} within {} ms (is a learner of fleet {:?} running and \
             reachable through --connect?)",
            keys.policy_latest(),
            args.timeout_ms,
            args.zenoh.fleet
        );
    };
    truth.check(&first, &args.zenoh.fleet)?;
    let mut last = truth.draw(&first, &args.out)?;
    report(&last, args.json)?;
    if args.watch {
        let stop = keyexprs::runtime::wait_for_stop(None);
        tokio::pin!(stop);
        loop {
            let bytes = tokio::select! {
                b = rx.recv() => match b { Some(b) => b, None => break },
                _ = &mut stop => break,
            };
            match decode::<Policy>(&bytes) {
                Ok(p) if p.version > last.version => {
                    truth.check(&p, &args.zenoh.fleet)?;
                    last = truth.draw(&p, &args.out)?;
                    report(&last, args.json)?;
                }
                Ok(_) => {}
                Err(e) => tracing::warn!("undecodable policy: {e}"),
            }
        }
    }
    session.close().await.map_err(anyhow::Error::from_boxed)?;
    Ok(last)
}

fn report(r: &Rendered, json: bool) -> anyhow::Result<()> {
    if json {
        println!("{}", serde_json::to_string(r)?);
    } else {
        println!("{}", r.line());
    }
    Ok(())
}

/// The learned type of every cell of `grid` in `p`: the majority over the cell's headings
/// whose known-ness is above 0 (`None`: no such heading).
pub fn learned_cells(grid: &SnakeGrid, p: &Policy) -> Vec<Option<u32>> {
    let known: Vec<Option<u32>> = p
        .types
        .iter()
        .zip(&p.knownness)
        .map(|(&t, &k)| (k > 0.0).then_some(t))
        .collect();
    cell_majority(grid, &known)
}
