//! The body's continuous displacement over one held primitive: the measurement the RAM's
//! discrete outcome `zeta(s, s')` is cut from (paper, Eq. 2–4 cluster these relocations
//! with a Gaussian `N(o | mu_ka, Sigma_ka)` per type and action).

use crate::model::RamError;
use serde::{Deserialize, Serialize};
use std::f32::consts::PI;

/// How the body moved over one primitive, in the frame of its pose when the primitive began:
/// `forward` along the start heading, `lateral` to its left, `turn` the heading change.
///
/// With start pose `(x0, y0, theta0)` and end pose `(x1, y1, theta1)`:
/// `forward = cos(theta0) dx + sin(theta0) dy`, `lateral = -sin(theta0) dx + cos(theta0) dy`,
/// `turn = wrap(theta1 - theta0)` in `[-pi, pi)`, with `(dx, dy) = (x1 - x0, y1 - y0)`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Displacement {
    /// Along the start heading, m.
    pub forward_m: f32,
    /// To the left of the start heading, m.
    pub lateral_m: f32,
    /// Heading change, rad, in `[-pi, pi)`.
    pub turn_rad: f32,
    /// Whether the body touched the arena's wall during the primitive: such a displacement
    /// tells of the wall, not of the terrain.
    pub wall_contact: bool,
    /// Whether less of the body than the on-cell rule asks lay over the start cell
    /// (`agents::envs::snake::OnCellRule`): such a displacement is partly made on a
    /// neighbouring cell's terrain. Set by the sender; `false` from [`Self::between`].
    pub off_cell: bool,
}

impl Displacement {
    /// No primitive moves the body further than this, m; a larger value is refused.
    pub const MAX_M: f32 = 10.0;

    /// The displacement from start pose `(x0, y0, theta0)` to end pose `(x1, y1, theta1)`
    /// (the formula in the type's docs).
    pub fn between(start: [f64; 3], end: [f64; 3], wall_contact: bool) -> Self {
        let (dx, dy) = (end[0] - start[0], end[1] - start[1]);
        let (sin, cos) = start[2].sin_cos();
        let turn = (end[2] - start[2] + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
            - std::f64::consts::PI;
        Displacement {
            forward_m: (cos * dx + sin * dy) as f32,
            lateral_m: (-sin * dx + cos * dy) as f32,
            turn_rad: turn as f32,
            wall_contact,
            off_cell: false,
        }
    }

    /// Whether the displacement tells of its start cell's terrain: neither a wall contact
    /// nor off-cell. Only such displacements enter the type likelihood.
    pub fn is_terrain_evidence(&self) -> bool {
        !self.wall_contact && !self.off_cell
    }

    /// The three components `[forward, lateral, turn]`.
    pub fn components(&self) -> [f32; 3] {
        [self.forward_m, self.lateral_m, self.turn_rad]
    }

    /// Checks that every component is finite, the distances at most [`Self::MAX_M`] and the
    /// turn within `[-pi, pi]`.
    pub fn validate(&self) -> Result<(), RamError> {
        let checks = [
            ("displacement forward", self.forward_m, Self::MAX_M),
            ("displacement lateral", self.lateral_m, Self::MAX_M),
            ("displacement turn", self.turn_rad, PI),
        ];
        for (what, value, bound) in checks {
            if !value.is_finite() {
                return Err(RamError::NotFinite {
                    what,
                    value: value as f64,
                });
            }
            if value.abs() > bound {
                return Err(RamError::OutOfBounds {
                    what,
                    value: value as f64,
                    bound: bound as f64,
                });
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_displacement_is_taken_in_the_start_frame() {
        // Facing +y, moving +y by 0.3 and -x by 0.1: forward 0.3, lateral +0.1 (left).
        let start = [1.0, 1.0, std::f64::consts::FRAC_PI_2];
        let d = Displacement::between(start, [0.9, 1.3, 3.0], false);
        assert!((d.forward_m - 0.3).abs() < 1e-6, "{d:?}");
        assert!((d.lateral_m - 0.1).abs() < 1e-6, "{d:?}");
        // The turn wraps: from pi/2 to 3.0 is +1.43, to -3.0 across pi is +1.71.
        assert!((d.turn_rad - (3.0 - std::f32::consts::FRAC_PI_2)).abs() < 1e-6);
        let wrapped = Displacement::between([0.0, 0.0, 3.0], [0.0, 0.0, -3.0], false);
        assert!((wrapped.turn_rad - (std::f32::consts::TAU - 6.0)).abs() < 1e-5);
        assert!(d.validate().is_ok());
    }

    #[test]
    fn non_finite_and_out_of_bounds_components_are_refused() {
        let bad = |f: fn(&mut Displacement)| {
            let mut d = Displacement::default();
            f(&mut d);
            d.validate().is_err()
        };
        assert!(bad(|d| d.forward_m = f32::NAN));
        assert!(bad(|d| d.lateral_m = 10.5));
        assert!(bad(|d| d.turn_rad = -3.2));
        assert!(bad(|d| d.turn_rad = f32::INFINITY));
        assert!(!bad(|d| d.forward_m = -9.9));
    }
}
