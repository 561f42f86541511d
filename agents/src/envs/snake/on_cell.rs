//! When a relocation is evidence of its start cell's terrain (issue 13, item 5).
//!
//! The body is about as long as a cell, so a relocation that starts near a cell's edge is
//! partly made on the neighbouring cell's terrain. Which neighbour depends on the heading,
//! since the body trails behind its centre of mass. A Gaussian per (type, heading, action)
//! has no term for that, and in `snake-types` such boundary relocations made a wrong map
//! fit the data better than the true one (`docs/snake_types.md`). So a relocation counts as
//! type evidence only when most of the body lay over its start cell, measured from the pose
//! alone, the same way on the sim and on the robot:
//!
//! ```text
//! share = (1 / 2n) sum over p in {start, end}, i in 0..n of
//!         [ p.xy + (i / (n - 1) - 1/2) L u(p.theta)  lies in cell(start) ]
//! off_cell = share < min_share
//! ```
//!
//! with `L` the body's tail-to-head length, `u(theta)` the unit heading and `n` =
//! [`CHORD_POINTS`]. An off-cell transition stays in the counts, so the planning law sees
//! it, and out of the type likelihood, as a wall contact does.

use super::geometry::{Pose2, SnakeGrid};
use crate::model::Displacement;
use serde::{Deserialize, Serialize};

/// Points sampled along the body's chord at each pose.
pub const CHORD_POINTS: usize = 9;

/// The on-cell rule of the module docs: the body length it measures with and the share of
/// the body that must lie over the start cell.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OnCellRule {
    /// `L`, the body's tail-to-head length, m (four 0.12 m links: 0.48).
    pub body_length_m: f64,
    /// `min_share`: a relocation with less of the body over its start cell is off-cell.
    pub min_share: f64,
}

impl Default for OnCellRule {
    /// `L = 0.48` m, `min_share = 0.9`: with 1 m cells, the share at which `snake-types`
    /// recovered the terrain map both told `K` and learning it; 0.75 left `auto` with
    /// boundary types of their own (`docs/snake_types.md`).
    fn default() -> Self {
        OnCellRule {
            body_length_m: 0.48,
            min_share: 0.9,
        }
    }
}

impl OnCellRule {
    /// Rejects a body length that is not positive and finite, and a share outside `[0, 1]`.
    pub fn validate(&self) -> Result<(), String> {
        let l = self.body_length_m;
        if !(l.is_finite() && l > 0.0) {
            return Err(format!(
                "mdp.on_cell.body_length_m = {l} must be finite and > 0"
            ));
        }
        if !(0.0..=1.0).contains(&self.min_share) {
            return Err(format!(
                "mdp.on_cell.min_share = {} must be in [0, 1]",
                self.min_share
            ));
        }
        Ok(())
    }

    /// `share`: the fraction of the body's chord over the cell of `start`, at `start` and
    /// `end` (module docs), on `grid`'s cells `cell_m` wide. A point off the grid is on no
    /// cell.
    pub fn share(&self, grid: SnakeGrid, cell_m: f64, start: Pose2, end: Pose2) -> f64 {
        let cell = grid.cell_of(cell_m, start.x, start.y);
        let on = |x: f64, y: f64| {
            let inside = grid.wall_clearance(cell_m, Pose2 { x, y, theta: 0.0 }) > 0.0;
            inside && grid.cell_of(cell_m, x, y) == cell
        };
        let mut hits = 0;
        for p in [start, end] {
            let (sin, cos) = p.theta.sin_cos();
            for i in 0..CHORD_POINTS {
                let t = (i as f64 / (CHORD_POINTS - 1) as f64 - 0.5) * self.body_length_m;
                hits += on(p.x + t * cos, p.y + t * sin) as usize;
            }
        }
        hits as f64 / (2 * CHORD_POINTS) as f64
    }

    /// `off_cell`: whether less than `min_share` of the body lay over the start cell.
    pub fn off_cell(&self, grid: SnakeGrid, cell_m: f64, start: Pose2, end: Pose2) -> bool {
        self.share(grid, cell_m, start, end) < self.min_share
    }

    /// The displacement from `start` to `end` ([`Pose2::displacement_to`]) with both of its
    /// flags: `wall_contact` as the sender measured it, `off_cell` by this rule.
    pub fn displacement(
        &self,
        (grid, cell_m): (SnakeGrid, f64),
        start: Pose2,
        end: Pose2,
        wall_contact: bool,
    ) -> Displacement {
        Displacement {
            off_cell: self.off_cell(grid, cell_m, start, end),
            ..start.displacement_to(end, wall_contact)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const GRID: SnakeGrid = SnakeGrid { nx: 8, ny: 8 };

    fn pose(x: f64, y: f64, theta: f64) -> Pose2 {
        Pose2 { x, y, theta }
    }

    #[test]
    fn a_body_inside_its_cell_is_on_cell_and_one_across_an_edge_is_not() {
        let rule = OnCellRule::default();
        // Centred in the 1 m cell (2, 3), facing +x, moving 0.1 m: all of it inside.
        let (a, b) = (pose(2.5, 3.5, 0.0), pose(2.6, 3.5, 0.0));
        assert_eq!(rule.share(GRID, 1.0, a, b), 1.0);
        assert!(!rule.off_cell(GRID, 1.0, a, b));
        // On the edge x = 3, facing +x: the front half is in the next cell.
        let (a, b) = (pose(2.98, 3.5, 0.0), pose(3.02, 3.5, 0.0));
        let share = rule.share(GRID, 1.0, a, b);
        assert!((0.4..0.6).contains(&share), "{share}");
        assert!(rule.off_cell(GRID, 1.0, a, b));
        // The same spot facing along the edge (+y) keeps the body in its cell at the start.
        let (a, b) = (pose(2.9, 3.5, 1.57), pose(2.9, 3.6, 1.57));
        assert_eq!(rule.share(GRID, 1.0, a, b), 1.0);
    }

    #[test]
    fn points_off_the_arena_are_on_no_cell_and_the_rule_validates() {
        let rule = OnCellRule::default();
        // At the wall facing it: the head half is outside the arena, not in the edge cell.
        let a = pose(0.05, 0.5, std::f64::consts::PI);
        assert!(rule.share(GRID, 1.0, a, a) < 0.75);
        assert!(rule.validate().is_ok());
        for bad in [
            OnCellRule {
                body_length_m: 0.0,
                ..rule
            },
            OnCellRule {
                body_length_m: f64::NAN,
                ..rule
            },
            OnCellRule {
                min_share: 1.5,
                ..rule
            },
        ] {
            assert!(bad.validate().is_err(), "{bad:?}");
        }
    }
}
