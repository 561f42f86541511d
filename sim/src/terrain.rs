//! The workspace: a grid of cells, each of one terrain type. The types are the hidden
//! `beta: S -> K` of the relocation action model: the physics reads them, the learner never
//! does.

use crate::config::{LayoutSource, SurfaceParams, Surfaces, TerrainConfig};
use agents::envs::snake::{ConfigError, SnakeGrid};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// The four terrain types.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum TerrainType {
    /// High sideways grip, easy rolling: the reference surface.
    Carpet,
    /// High rolling resistance and viscous drag.
    Sand,
    /// Low friction in every direction: the wheels skid.
    Smooth,
    /// Carpet on an incline.
    Slope,
}

impl TerrainType {
    /// All types, in index order.
    pub const ALL: [TerrainType; 4] = [
        TerrainType::Carpet,
        TerrainType::Sand,
        TerrainType::Smooth,
        TerrainType::Slope,
    ];

    /// The map-file character.
    pub fn symbol(self) -> char {
        match self {
            TerrainType::Carpet => 'c',
            TerrainType::Sand => 's',
            TerrainType::Smooth => 'f',
            TerrainType::Slope => 'r',
        }
    }

    /// The type of a map-file character.
    pub fn from_symbol(c: char) -> Option<Self> {
        Self::ALL.into_iter().find(|t| t.symbol() == c)
    }

    /// Index in [`TerrainType::ALL`].
    pub fn index(self) -> usize {
        self as usize
    }

    /// This type's surface parameters.
    pub fn surface(self, s: &Surfaces) -> SurfaceParams {
        match self {
            TerrainType::Carpet => s.carpet,
            TerrainType::Sand => s.sand,
            TerrainType::Smooth => s.smooth,
            TerrainType::Slope => s.slope,
        }
    }
}

/// The fastest a wall pushes a penetrating element back out, m/s.
pub const WALL_PUSH_SPEED: f64 = 0.05;

/// A grid of typed cells, row-major from the lower-left cell `(0, 0)`.
#[derive(Debug, Clone, PartialEq)]
pub struct Terrain {
    nx: usize,
    ny: usize,
    cell_m: f64,
    types: Vec<TerrainType>,
    surfaces: [SurfaceParams; 4],
}

impl Terrain {
    /// Builds the layout the config names.
    pub fn from_config(c: &TerrainConfig) -> Result<Self, ConfigError> {
        let types = match &c.layout {
            LayoutSource::Seeded { seed, patches } => seeded_layout(c.nx, c.ny, *seed, *patches),
            LayoutSource::Rows(rows) => parse_rows(c.nx, c.ny, rows)?,
            LayoutSource::MapFile(path) => {
                let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
                    path: path.clone(),
                    source,
                })?;
                let rows: Vec<String> = text
                    .lines()
                    .map(str::trim)
                    .filter(|l| !l.is_empty() && !l.starts_with('#'))
                    .map(String::from)
                    .collect();
                parse_rows(c.nx, c.ny, &rows)?
            }
        };
        Ok(Self::with_types(c, types))
    }

    /// A grid of one type everywhere (tests and benchmarks).
    pub fn uniform(c: &TerrainConfig, t: TerrainType) -> Self {
        Self::with_types(c, vec![t; c.nx * c.ny])
    }

    fn with_types(c: &TerrainConfig, types: Vec<TerrainType>) -> Self {
        Terrain {
            nx: c.nx,
            ny: c.ny,
            cell_m: c.cell_m,
            types,
            surfaces: TerrainType::ALL.map(|t| t.surface(&c.surfaces)),
        }
    }

    /// Cells along x.
    pub fn nx(&self) -> usize {
        self.nx
    }

    /// Cells along y.
    pub fn ny(&self) -> usize {
        self.ny
    }

    /// Cell side, m.
    pub fn cell_m(&self) -> f64 {
        self.cell_m
    }

    /// The arena size `(width, height)`, m.
    pub fn extent(&self) -> (f64, f64) {
        (self.nx as f64 * self.cell_m, self.ny as f64 * self.cell_m)
    }

    /// The cell holding a point, clamped to the grid.
    pub fn cell_of(&self, x: f64, y: f64) -> (usize, usize) {
        self.grid().cell_of(self.cell_m, x, y)
    }

    /// The grid of the MDP's states over this terrain.
    pub fn grid(&self) -> SnakeGrid {
        SnakeGrid {
            nx: self.nx,
            ny: self.ny,
        }
    }

    /// The type of cell `(cx, cy)`.
    pub fn type_at(&self, cx: usize, cy: usize) -> TerrainType {
        self.types[cy * self.nx + cx]
    }

    /// The surface under a point (the nearest cell outside the grid).
    pub fn surface_at(&self, x: f64, y: f64) -> &SurfaceParams {
        let (cx, cy) = self.cell_of(x, y);
        &self.surfaces[self.type_at(cx, cy).index()]
    }

    /// The arena walls' force on a body element, N: an inelastic, frictionless barrier at
    /// the grid edge. Past a wall, the outward velocity is cancelled in one step and the
    /// penetration is pushed back at a rate of `1 / (4 dt)`, at most [`WALL_PUSH_SPEED`]
    /// (Baumgarte stabilisation that cannot fling the body).
    pub fn wall_force(&self, p: [f64; 2], v: [f64; 2], mass: f64, dt: f64) -> [f64; 2] {
        let (w, h) = self.extent();
        let axis = |x: f64, v: f64, hi: f64| {
            let depth = if x < 0.0 {
                x
            } else if x > hi {
                x - hi
            } else {
                return 0.0;
            };
            let outward = if depth * v > 0.0 { v } else { 0.0 };
            let push = (depth / (4.0 * dt)).clamp(-WALL_PUSH_SPEED, WALL_PUSH_SPEED);
            -mass * (outward + push) / dt
        };
        [axis(p[0], v[0], w), axis(p[1], v[1], h)]
    }

    /// The layout as map rows, top row first (the `Rows` format).
    pub fn to_rows(&self) -> Vec<String> {
        (0..self.ny)
            .rev()
            .map(|cy| {
                (0..self.nx)
                    .map(|cx| self.type_at(cx, cy).symbol())
                    .collect()
            })
            .collect()
    }
}

/// A Voronoi map: `patches` random sites with random types; each cell takes its nearest site's.
fn seeded_layout(nx: usize, ny: usize, seed: u64, patches: usize) -> Vec<TerrainType> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let sites: Vec<(f64, f64, TerrainType)> = (0..patches.max(1))
        .map(|i| {
            // The first four sites take each type once, so every type is present.
            let t = if i < 4 {
                TerrainType::ALL[i]
            } else {
                TerrainType::ALL[rng.random_range(0..4)]
            };
            (
                rng.random_range(0.0..nx as f64),
                rng.random_range(0.0..ny as f64),
                t,
            )
        })
        .collect();
    let mut types = Vec::with_capacity(nx * ny);
    for cy in 0..ny {
        for cx in 0..nx {
            let (px, py) = (cx as f64 + 0.5, cy as f64 + 0.5);
            let nearest = sites
                .iter()
                .min_by(|a, b| {
                    let da = (a.0 - px).powi(2) + (a.1 - py).powi(2);
                    let db = (b.0 - px).powi(2) + (b.1 - py).powi(2);
                    da.total_cmp(&db)
                })
                .expect("at least one site");
            types.push(nearest.2);
        }
    }
    types
}

fn parse_rows(nx: usize, ny: usize, rows: &[String]) -> Result<Vec<TerrainType>, ConfigError> {
    if rows.len() != ny {
        return Err(ConfigError::Invalid(format!(
            "map has {} rows, the grid {ny}",
            rows.len()
        )));
    }
    let mut types = vec![TerrainType::Carpet; nx * ny];
    for (r, row) in rows.iter().enumerate() {
        let cy = ny - 1 - r;
        let chars: Vec<char> = row.chars().collect();
        if chars.len() != nx {
            return Err(ConfigError::Invalid(format!(
                "map row {r} has {} cells, the grid {nx}",
                chars.len()
            )));
        }
        for (cx, &ch) in chars.iter().enumerate() {
            types[cy * nx + cx] = TerrainType::from_symbol(ch).ok_or_else(|| {
                ConfigError::Invalid(format!("map row {r}: unknown terrain '{ch}'"))
            })?;
        }
    }
    Ok(types)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seeded_layout_is_deterministic_and_has_every_type() {
        let c = TerrainConfig::default();
        let a = Terrain::from_config(&c).unwrap();
        assert_eq!(a, Terrain::from_config(&c).unwrap());
        for t in TerrainType::ALL {
            assert!(a.types.contains(&t), "{t:?} missing");
        }
        let other = TerrainConfig {
            layout: LayoutSource::Seeded {
                seed: 8,
                patches: 6,
            },
            ..c
        };
        assert_ne!(a.types, Terrain::from_config(&other).unwrap().types);
    }

    #[test]
    fn rows_round_trip_and_orient_top_row_first() {
        let c = TerrainConfig {
            nx: 3,
            ny: 2,
            layout: LayoutSource::Rows(vec!["csf".into(), "rcc".into()]),
            ..TerrainConfig::default()
        };
        let t = Terrain::from_config(&c).unwrap();
        assert_eq!(t.type_at(0, 0), TerrainType::Slope);
        assert_eq!(t.type_at(2, 1), TerrainType::Smooth);
        assert_eq!(t.to_rows(), vec!["csf", "rcc"]);
        let bad = TerrainConfig {
            layout: LayoutSource::Rows(vec!["csx".into(), "rcc".into()]),
            ..c
        };
        assert!(Terrain::from_config(&bad).is_err());
    }

    #[test]
    fn walls_push_back_only_outside() {
        let half_metre = TerrainConfig {
            cell_m: 0.5,
            ..TerrainConfig::default()
        };
        let t = Terrain::uniform(&half_metre, TerrainType::Carpet);
        assert_eq!(t.wall_force([1.0, 1.0], [5.0, -5.0], 0.1, 0.01), [0.0, 0.0]);
        let f = t.wall_force([-0.01, 4.01], [-0.2, 0.0], 0.1, 0.01);
        assert!(f[0] > 0.0 && f[1] < 0.0, "{f:?}");
        // The outward velocity is cancelled: v + f dt / m points back inside.
        assert!(-0.2 + f[0] * 0.01 / 0.1 > 0.0);
    }

    #[test]
    fn points_outside_clamp_to_the_edge_cells() {
        let half_metre = TerrainConfig {
            cell_m: 0.5,
            ..TerrainConfig::default()
        };
        let t = Terrain::uniform(&half_metre, TerrainType::Carpet);
        assert_eq!(t.cell_of(-1.0, 0.6), (0, 1));
        assert_eq!(t.cell_of(100.0, 3.99), (7, 7));
    }
}
