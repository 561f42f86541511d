//! The grid geometry of the snake MDP: states `(cell x, cell y, heading sector)` and the
//! next-state function `eta`, with no physics.
//!
//! A state is the cell holding the centre of mass and the nearest of four headings
//! (0 = +x, 1 = +y, 2 = -x, 3 = -y) to the tail-to-head chord: `s = (y * nx + x) * 4 + h`.
//! With headings on the grid axes, a body-frame step of at most one cell is exactly one of the
//! nine neighbouring cells, so `eta` maps the 27 outcomes one-to-one onto the neighbouring
//! (cell, heading) states and the observed outcome is `zeta(s, s')` with no rounding of its
//! own (eight sectors would make diagonal headings' steps land between cells). `eta` clamps at
//! the walls; a longer relocation is saturated to one cell (and a half turn to one sector,
//! in the direction the body actually turned).

use super::relocation::{Relocation, N_OUTCOMES};
use crate::model::{Displacement, OutcomeId, Ram, RamSpec, Sites, StateId};
use std::f64::consts::FRAC_PI_2;

/// Number of heading sectors.
pub const HEADING_SECTORS: usize = 4;

/// The unit grid step of each heading sector.
const SECTOR_DIR: [(i64, i64); HEADING_SECTORS] = [(1, 0), (0, 1), (-1, 0), (0, -1)];

/// A planar pose: position (m) and heading (rad, from +x).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose2 {
    /// x, m.
    pub x: f64,
    /// y, m.
    pub y: f64,
    /// Heading, rad.
    pub theta: f64,
}

impl Pose2 {
    /// The body's displacement from this pose to `end`, in this pose's frame
    /// ([`Displacement::between`]), with `wall_contact` as measured over it.
    pub fn displacement_to(self, end: Pose2, wall_contact: bool) -> Displacement {
        Displacement::between(
            [self.x, self.y, self.theta],
            [end.x, end.y, end.theta],
            wall_contact,
        )
    }
}

/// A decoded state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CellState {
    /// Cell column.
    pub x: usize,
    /// Cell row.
    pub y: usize,
    /// Heading sector.
    pub heading: usize,
}

/// The grid geometry of the MDP: encodes states and applies outcomes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SnakeGrid {
    /// Cells along x.
    pub nx: usize,
    /// Cells along y.
    pub ny: usize,
}

impl SnakeGrid {
    /// The distance from `pose`'s position to the nearest edge of the `nx x ny` arena of
    /// `cell_m` cells, m (negative outside it).
    pub fn wall_clearance(&self, cell_m: f64, pose: Pose2) -> f64 {
        let (w, h) = (self.nx as f64 * cell_m, self.ny as f64 * cell_m);
        pose.x.min(pose.y).min(w - pose.x).min(h - pose.y)
    }

    /// Number of states `nx * ny * 4`.
    pub fn n_states(&self) -> usize {
        self.nx * self.ny * HEADING_SECTORS
    }

    /// The state index of a cell and heading.
    pub fn encode(&self, c: CellState) -> StateId {
        ((c.y * self.nx + c.x) * HEADING_SECTORS + c.heading) as StateId
    }

    /// The cell and heading of a state index.
    pub fn decode(&self, s: StateId) -> CellState {
        let s = s as usize;
        let cell = s / HEADING_SECTORS;
        CellState {
            x: cell % self.nx,
            y: cell / self.nx,
            heading: s % HEADING_SECTORS,
        }
    }

    /// The cell holding a point on cells `cell_m` wide, clamped to the grid.
    pub fn cell_of(&self, cell_m: f64, x: f64, y: f64) -> (usize, usize) {
        let clampi = |v: f64, n: usize| (v / cell_m).floor().clamp(0.0, (n - 1) as f64) as usize;
        (clampi(x, self.nx), clampi(y, self.ny))
    }

    /// The discretised state of a pose on cells `cell_m` wide: its cell and nearest sector.
    pub fn discretise(&self, cell_m: f64, pose: Pose2) -> StateId {
        let (x, y) = self.cell_of(cell_m, pose.x, pose.y);
        let sector = (pose.theta / FRAC_PI_2)
            .round()
            .rem_euclid(HEADING_SECTORS as f64) as usize;
        self.encode(CellState {
            x,
            y,
            heading: sector % HEADING_SECTORS,
        })
    }

    /// `eta(s, o)`: the body-frame relocation applied on the grid, clamped at the walls.
    pub fn eta(&self, s: StateId, o: OutcomeId) -> StateId {
        let c = self.decode(s);
        let r = Relocation::from_index(o);
        let (fx, fy) = SECTOR_DIR[c.heading];
        let (lx, ly) = SECTOR_DIR[(c.heading + 1) % HEADING_SECTORS];
        let x = c.x as i64 + r.forward as i64 * fx + r.lateral as i64 * lx;
        let y = c.y as i64 + r.forward as i64 * fy + r.lateral as i64 * ly;
        self.encode(CellState {
            x: x.clamp(0, self.nx as i64 - 1) as usize,
            y: y.clamp(0, self.ny as i64 - 1) as usize,
            heading: (c.heading as i64 + r.turn as i64).rem_euclid(HEADING_SECTORS as i64) as usize,
        })
    }

    /// The observed outcome of moving from `s` to `next` while the heading turned by
    /// `turned` rad, and whether it had to be saturated to one cell or one sector.
    pub fn observe(&self, s: StateId, next: StateId, turned: f64) -> (OutcomeId, bool) {
        let (a, b) = (self.decode(s), self.decode(next));
        let dx = b.x as i64 - a.x as i64;
        let dy = b.y as i64 - a.y as i64;
        let (sx, sy) = (dx.clamp(-1, 1), dy.clamp(-1, 1));
        let (fx, fy) = SECTOR_DIR[a.heading];
        let (lx, ly) = SECTOR_DIR[(a.heading + 1) % HEADING_SECTORS];
        let dh = (b.heading as i64 - a.heading as i64).rem_euclid(HEADING_SECTORS as i64);
        let turn = match dh {
            0 => 0,
            1 => 1,
            3 => -1,
            _ => {
                if turned >= 0.0 {
                    1
                } else {
                    -1
                }
            }
        };
        let r = Relocation {
            forward: (sx * fx + sy * fy) as i8,
            lateral: (sx * lx + sy * ly) as i8,
            turn,
        };
        (r.index(), sx != dx || sy != dy || dh == 2)
    }

    /// Each cell one site (its terrain is one latent type), the heading sector its frame.
    pub fn sites(&self) -> Sites {
        let (site, frame) = (0..self.n_states() as StateId)
            .map(|s| {
                let c = self.decode(s);
                ((c.y * self.nx + c.x) as u32, c.heading as u8)
            })
            .unzip();
        Sites::new(site, frame).expect("every cell has its four headings")
    }

    /// The relocation action model: `eta` for every state and outcome.
    pub fn ram(&self, n_actions: usize) -> Ram {
        let spec = RamSpec::new(self.n_states(), n_actions, N_OUTCOMES);
        let eta = (0..self.n_states() as StateId)
            .flat_map(|s| (0..N_OUTCOMES as OutcomeId).map(move |o| (s, o)))
            .map(|(s, o)| self.eta(s, o))
            .collect();
        Ram::new(spec, eta).expect("the snake grid's eta is well formed")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cell(x: usize, y: usize, heading: usize) -> CellState {
        CellState { x, y, heading }
    }

    fn reloc(forward: i8, lateral: i8, turn: i8) -> Relocation {
        Relocation {
            forward,
            lateral,
            turn,
        }
    }

    #[test]
    fn eta_moves_in_the_body_frame_and_clamps_at_walls() {
        let g = SnakeGrid { nx: 5, ny: 4 };
        let s = g.encode(cell(2, 2, 1));
        let fwd_left_ccw = reloc(1, 1, 1);
        // Heading +y: forward is +y, left is -x, a ccw turn gives sector 2.
        assert_eq!(g.decode(g.eta(s, fwd_left_ccw.index())), cell(1, 3, 2));
        let corner = g.encode(cell(4, 3, 0));
        let fwd = reloc(1, 0, 0);
        assert_eq!(g.eta(corner, fwd.index()), corner);
    }

    #[test]
    fn observe_inverts_eta_away_from_walls() {
        let g = SnakeGrid { nx: 6, ny: 6 };
        for h in 0..4 {
            let s = g.encode(cell(3, 2, h));
            for o in 0..N_OUTCOMES as OutcomeId {
                let next = g.eta(s, o);
                assert_eq!(g.observe(s, next, 0.0), (o, false), "h {h} o {o}");
            }
        }
    }

    #[test]
    fn long_moves_saturate_and_are_flagged() {
        let g = SnakeGrid { nx: 6, ny: 6 };
        let s = g.encode(cell(1, 1, 0));
        let far = g.encode(cell(3, 1, 2));
        let (o, sat) = g.observe(s, far, -3.0);
        assert!(sat);
        assert_eq!(Relocation::from_index(o), reloc(1, 0, -1));
    }

    #[test]
    fn discretise_takes_the_cell_and_the_nearest_sector() {
        let g = SnakeGrid { nx: 4, ny: 3 };
        let pose = Pose2 {
            x: 1.26,
            y: 0.4,
            theta: 2.0,
        };
        assert_eq!(g.decode(g.discretise(0.5, pose)), cell(2, 0, 1));
        let outside = Pose2 {
            x: -1.0,
            y: 9.0,
            theta: -1.6,
        };
        assert_eq!(g.decode(g.discretise(0.5, outside)), cell(0, 2, 3));
    }
}
