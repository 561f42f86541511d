//! Pictures of the snake MDP: the true terrain map (with goals, hazards and optionally a
//! rollout of the body) and, beside it, the learned type map, as SVG (plotters).
//!
//! The learner reports one type per *state* `(x, y, heading)`; a picture has one colour per
//! *cell*, so [`cell_majority`] gives each cell the type most of its known headings carry.
//! [`agreement`] scores a learned cell map against the terrain so that a picture comes with a
//! number, and [`cells_csv`] / [`parse_cells_csv`] are the per-cell `x,y,type` file the
//! `render` binary reads and `snakectl render` writes.

use crate::terrain::{Terrain, TerrainType};
use agents::envs::snake::MdpConfig;
use agents::envs::snake::SnakeGrid;
use anyhow::{bail, Context};
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use std::collections::BTreeMap;
use std::io::Write;
use std::path::Path;

/// The learned type of every cell (`y * nx + x`): the most frequent type among the cell's
/// headings whose type is known (`state_types[s]` is `None` for a state the learner does not
/// know), the smallest type on a tie, `None` when no heading of the cell is known. States
/// beyond the grid are ignored.
pub fn cell_majority(grid: &SnakeGrid, state_types: &[Option<u32>]) -> Vec<Option<u32>> {
    let mut votes: Vec<BTreeMap<u32, usize>> = vec![BTreeMap::new(); grid.nx * grid.ny];
    for (s, t) in state_types.iter().enumerate().take(grid.n_states()) {
        if let Some(k) = t {
            let c = grid.decode(s as agents::model::StateId);
            *votes[c.y * grid.nx + c.x].entry(*k).or_default() += 1;
        }
    }
    votes
        .iter()
        .map(|v| {
            // `max_by_key` keeps the last maximum; iterate from the largest type down so
            // that the smallest type wins a tie.
            v.iter().rev().max_by_key(|(_, &n)| n).map(|(&k, _)| k)
        })
        .collect()
}

/// How well a learned cell map matches the true terrain, over the cells with a learned type.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Agreement {
    /// Cells with a learned type.
    pub known_cells: usize,
    /// All cells.
    pub cells: usize,
    /// Fraction of the known cells whose learned type is their terrain type under the best
    /// one-to-one matching of learned types to terrain types (unmatched types count wrong).
    pub matched: f64,
    /// The adjusted Rand index of the learned and true partitions of the known cells
    /// ([`agents::experiment::adjusted_rand_index`]).
    pub ari: f64,
}

/// Scores `cells` (as from [`cell_majority`]) against `terrain`; `None` when no cell has a
/// learned type or the map is not the terrain's size.
pub fn agreement(terrain: &Terrain, cells: &[Option<u32>]) -> Option<Agreement> {
    if cells.len() != terrain.nx() * terrain.ny() {
        return None;
    }
    let (truth, learned): (Vec<u32>, Vec<u32>) = cells
        .iter()
        .enumerate()
        .filter_map(|(i, k)| {
            let t = terrain.type_at(i % terrain.nx(), i / terrain.nx());
            k.map(|k| (t.index() as u32, k))
        })
        .unzip();
    if truth.is_empty() {
        return None;
    }
    Some(Agreement {
        known_cells: truth.len(),
        cells: cells.len(),
        matched: best_matching(&truth, &learned) as f64 / truth.len() as f64,
        ari: agents::experiment::adjusted_rand_index(&truth, &learned),
    })
}

/// The most items a one-to-one map from learned labels to the terrain types can get right:
/// a dynamic programme over the learned labels and the set of terrain types already taken
/// (exact; `O(L 2^T T)` for `L` labels and the `T = 4` types).
fn best_matching(truth: &[u32], learned: &[u32]) -> usize {
    let n_true = TerrainType::ALL.len();
    let mut table: BTreeMap<u32, Vec<usize>> = BTreeMap::new();
    for (&t, &k) in truth.iter().zip(learned) {
        table.entry(k).or_insert_with(|| vec![0; n_true])[t as usize] += 1;
    }
    let full = 1usize << n_true;
    let mut best: Vec<Option<usize>> = vec![None; full];
    best[0] = Some(0);
    for row in table.values() {
        let mut next = best.clone();
        for (mask, got) in best.iter().enumerate() {
            let Some(got) = *got else { continue };
            for (t, &n) in row.iter().enumerate().filter(|(t, _)| mask & (1 << t) == 0) {
                let slot = &mut next[mask | (1 << t)];
                *slot = Some(slot.map_or(got + n, |s| s.max(got + n)));
            }
        }
        best = next;
    }
    best.into_iter().flatten().max().unwrap_or(0)
}

/// The per-cell CSV: a header `x,y,type` and one line per cell, `type` empty when unknown.
pub fn cells_csv(nx: usize, cells: &[Option<u32>]) -> String {
    let mut out = String::from("x,y,type\n");
    for (i, k) in cells.iter().enumerate() {
        let k = k.map(|k| k.to_string()).unwrap_or_default();
        out.push_str(&format!("{},{},{k}\n", i % nx, i / nx));
    }
    out
}

/// Parses `x,y,type` lines into an `nx * ny` cell map (`y * nx + x`). A header line, cells
/// left out and an empty `type` are allowed (those cells are unknown).
pub fn parse_cells_csv(text: &str, nx: usize, ny: usize) -> anyhow::Result<Vec<Option<u32>>> {
    let mut cells = vec![None; nx * ny];
    for (i, line) in text.lines().enumerate() {
        let f: Vec<&str> = line.split(',').map(str::trim).collect();
        if line.trim().is_empty() || (i == 0 && f[0].parse::<usize>().is_err()) {
            continue;
        }
        let cell = match f.as_slice() {
            [x, y, k] => x
                .parse::<usize>()
                .ok()
                .zip(y.parse::<usize>().ok())
                .filter(|&(x, y)| x < nx && y < ny)
                .zip(if k.is_empty() {
                    Some(None)
                } else {
                    k.parse::<u32>().ok().map(Some)
                }),
            _ => None,
        };
        match cell {
            Some(((x, y), k)) => cells[y * nx + x] = k,
            None => bail!("line {}: expected x,y,type inside the grid", i + 1),
        }
    }
    Ok(cells)
}

/// Writes `bytes` to `path` atomically (creating the directory if needed): a temp file beside
/// it, fsynced, renamed over `path`, the directory fsynced ([`atomic_write_file`]).
pub fn write_atomically(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let mut f = atomic_write_file::AtomicWriteFile::open(path)
        .with_context(|| format!("creating a temp file for {}", path.display()))?;
    f.write_all(bytes)?;
    f.commit()
        .with_context(|| format!("replacing {}", path.display()))?;
    Ok(())
}

/// What to draw: the true map (always) and, when given, the rollout on it and the learned
/// type map beside it.
pub struct Scene<'a> {
    /// The true layout.
    pub terrain: &'a Terrain,
    /// Goals (circles) and hazards (crosses).
    pub mdp: &'a MdpConfig,
    /// Caption of the true map.
    pub caption: String,
    /// The body's centre line after every primitive, oldest first (empty: no rollout).
    pub bodies: &'a [Vec<[f64; 2]>],
    /// The learned type map (`y * nx + x`, unknown cells blank) and its caption.
    pub learned: Option<(&'a [Option<u32>], String)>,
}

/// The fill of a terrain type on the true map.
fn terrain_color(t: TerrainType) -> RGBColor {
    match t {
        TerrainType::Carpet => RGBColor(200, 170, 140),
        TerrainType::Sand => RGBColor(240, 220, 130),
        TerrainType::Smooth => RGBColor(190, 225, 245),
        TerrainType::Slope => RGBColor(170, 210, 160),
    }
}

/// The fill of learned type `k` (a qualitative palette, cycled).
fn learned_color(k: u32) -> RGBColor {
    const PALETTE: [RGBColor; 8] = [
        RGBColor(141, 211, 199),
        RGBColor(255, 255, 179),
        RGBColor(190, 186, 218),
        RGBColor(251, 128, 114),
        RGBColor(128, 177, 211),
        RGBColor(253, 180, 98),
        RGBColor(179, 222, 105),
        RGBColor(252, 205, 229),
    ];
    PALETTE[k as usize % PALETTE.len()]
}

type Area<'a> = DrawingArea<SVGBackend<'a>, plotters::coord::Shift>;
type MapChart<'a, 'b> =
    ChartContext<'a, SVGBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// Draws the cells of a map panel, each coloured by `color(cx, cy)`, and returns the chart.
fn map_panel<'a, 'b>(
    area: &'a Area<'b>,
    title: &str,
    terrain: &Terrain,
    color: impl Fn(usize, usize) -> RGBColor,
) -> anyhow::Result<MapChart<'a, 'b>> {
    let (w, h) = terrain.extent();
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 18))
        .margin(10)
        .x_label_area_size(25)
        .y_label_area_size(30)
        .build_cartesian_2d(0.0..w, 0.0..h)?;
    chart.configure_mesh().disable_mesh().draw()?;
    let c = terrain.cell_m();
    for cy in 0..terrain.ny() {
        for cx in 0..terrain.nx() {
            let (x0, y0) = (cx as f64 * c, cy as f64 * c);
            chart.draw_series(std::iter::once(Rectangle::new(
                [(x0, y0), (x0 + c, y0 + c)],
                color(cx, cy).filled(),
            )))?;
        }
    }
    Ok(chart)
}

/// Draws the goals, hazards and the rollout (bodies fading from old to new, and the
/// centre-of-mass path) on the true map.
fn draw_task_and_rollout(chart: &mut MapChart, scene: &Scene) -> anyhow::Result<()> {
    let c = scene.terrain.cell_m();
    let centre = |[x, y]: [usize; 2]| ((x as f64 + 0.5) * c, (y as f64 + 0.5) * c);
    chart.draw_series(
        scene
            .mdp
            .goals
            .iter()
            .map(|&g| Circle::new(centre(g), 8, BLACK).into_dyn())
            .chain(
                scene
                    .mdp
                    .hazards
                    .iter()
                    .map(|&h| Cross::new(centre(h), 8, RED).into_dyn()),
            ),
    )?;
    if scene.bodies.is_empty() {
        return Ok(());
    }
    let n = scene.bodies.len().max(2) as f64;
    for (i, body) in scene.bodies.iter().enumerate() {
        let shade = (200.0 * (1.0 - i as f64 / (n - 1.0))) as u8;
        chart.draw_series(LineSeries::new(
            body.iter().map(|p| (p[0], p[1])),
            RGBColor(shade, shade, 255).stroke_width(3),
        ))?;
    }
    let com = scene.bodies.iter().filter(|b| !b.is_empty()).map(|b| {
        let k = b.len() as f64;
        let s = b.iter().fold((0.0, 0.0), |a, p| (a.0 + p[0], a.1 + p[1]));
        (s.0 / k, s.1 / k)
    });
    chart.draw_series(LineSeries::new(com, BLACK.stroke_width(1)))?;
    Ok(())
}

/// The scene as an SVG document.
pub fn scene_svg(scene: &Scene) -> anyhow::Result<String> {
    let terrain = scene.terrain;
    if let Some((cells, _)) = &scene.learned {
        if cells.len() != terrain.nx() * terrain.ny() {
            bail!(
                "a learned map of {} cells for a {}x{} terrain",
                cells.len(),
                terrain.nx(),
                terrain.ny()
            );
        }
    }
    let width = if scene.learned.is_some() { 1200 } else { 620 };
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (width, 640)).into_drawing_area();
        root.fill(&WHITE)?;
        let (left, right) = root.split_horizontally(width / 2);
        let true_area = if scene.learned.is_some() {
            &left
        } else {
            &root
        };
        let mut chart = map_panel(true_area, &scene.caption, terrain, |x, y| {
            terrain_color(terrain.type_at(x, y))
        })?;
        draw_task_and_rollout(&mut chart, scene)?;
        if let Some((cells, caption)) = &scene.learned {
            map_panel(&right, caption, terrain, |x, y| {
                cells[y * terrain.nx() + x].map_or(WHITE, learned_color)
            })?;
        }
        root.present()?;
    }
    Ok(svg)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::TerrainConfig;
    use agents::envs::snake::CellState;

    fn grid() -> SnakeGrid {
        SnakeGrid { nx: 3, ny: 2 }
    }

    /// Per-state types from `(x, y, heading, type)` entries; every other state unknown.
    fn states(known: &[(usize, usize, usize, u32)]) -> Vec<Option<u32>> {
        let g = grid();
        let mut t = vec![None; g.n_states()];
        for &(x, y, heading, k) in known {
            t[g.encode(CellState { x, y, heading }) as usize] = Some(k);
        }
        t
    }

    #[test]
    fn a_cell_takes_the_majority_type_of_its_known_headings() {
        let t = states(&[
            (0, 0, 0, 2),
            (0, 0, 1, 1),
            (0, 0, 3, 2),
            (2, 1, 2, 5),
            (1, 1, 0, 4),
            (1, 1, 1, 3),
        ]);
        let cells = cell_majority(&grid(), &t);
        // Row-major cells: (0,0) (1,0) (2,0) (0,1) (1,1) (2,1).
        assert_eq!(cells, [Some(2), None, None, None, Some(3), Some(5)]);
    }

    #[test]
    fn a_cell_with_every_heading_agreeing_keeps_that_type_and_states_beyond_the_grid_are_ignored() {
        let mut t = states(&[(1, 0, 0, 7), (1, 0, 1, 7), (1, 0, 2, 7), (1, 0, 3, 7)]);
        t.push(Some(0));
        let cells = cell_majority(&grid(), &t);
        assert_eq!(cells, [None, Some(7), None, None, None, None]);
    }

    fn four_band_terrain() -> Terrain {
        // Columns 0-1 carpet, 2-3 sand, 4-5 smooth, 6-7 slope.
        let rows: Vec<String> = (0..8).map(|_| "ccssffrr".to_owned()).collect();
        let cfg = TerrainConfig {
            layout: crate::config::LayoutSource::Rows(rows),
            ..TerrainConfig::default()
        };
        Terrain::from_config(&cfg).unwrap()
    }

    #[test]
    fn agreement_finds_the_best_relabelling() {
        let terrain = four_band_terrain();
        // Learned labels are the terrain bands renamed (carpet 9, sand 0, smooth 4, slope 1).
        let rename = [9, 0, 4, 1];
        let mut cells: Vec<Option<u32>> = (0..64).map(|i| Some(rename[(i % 8) / 2])).collect();
        let a = agreement(&terrain, &cells).unwrap();
        assert_eq!((a.known_cells, a.matched), (64, 1.0));
        assert!((a.ari - 1.0).abs() < 1e-12);
        // Merge smooth into sand's label: those 16 cells cannot match; 2 cells unknown.
        for (i, c) in cells.iter_mut().enumerate() {
            if (i % 8) / 2 == 2 {
                *c = Some(0);
            }
        }
        cells[0] = None;
        cells[63] = None;
        let a = agreement(&terrain, &cells).unwrap();
        assert_eq!(a.known_cells, 62);
        assert!((a.matched - 46.0 / 62.0).abs() < 1e-12, "{}", a.matched);
        assert!(a.ari < 1.0);
        assert_eq!(agreement(&terrain, &[None; 64]), None);
    }

    #[test]
    fn the_csv_round_trips_and_bad_lines_are_refused() {
        let cells = vec![Some(1), None, Some(0), None, Some(12), None];
        let text = cells_csv(3, &cells);
        assert_eq!(text.lines().count(), 7);
        assert_eq!(parse_cells_csv(&text, 3, 2).unwrap(), cells);
        assert!(parse_cells_csv("x,y,type\n3,0,1\n", 3, 2).is_err());
        assert!(parse_cells_csv("0,0\n", 3, 2).is_err());
        assert!(parse_cells_csv("0,0,x\n", 3, 2).is_err());
    }

    #[test]
    fn the_scene_draws_both_maps() {
        let terrain = four_band_terrain();
        let cells: Vec<Option<u32>> = (0..64).map(|i| (i % 2 == 0).then_some(3)).collect();
        let mdp = MdpConfig::default();
        let scene = Scene {
            terrain: &terrain,
            mdp: &mdp,
            caption: "true".into(),
            bodies: &[],
            learned: Some((&cells, "learned".into())),
        };
        let svg = scene_svg(&scene).unwrap();
        assert!(svg.starts_with("<svg") && svg.contains("learned"));
        let short = [None; 3];
        let bad = Scene {
            learned: Some((&short, "learned".into())),
            ..scene
        };
        assert!(scene_svg(&bad).is_err());
    }
}
