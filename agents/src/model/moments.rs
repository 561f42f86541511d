//! Sufficient statistics of the continuous relocations: per state-action the weighted moments
//! of the displacements `x = (forward, lateral, turn)` it was seen to produce.
//!
//! For samples `x_i` with weights `w_i` the moments are `W = sum w_i`, `S = sum w_i x_i` and
//! `O = sum w_i x_i x_i^T`. They are all a Gaussian likelihood needs (paper, Eq. 2–4):
//!
//! ```text
//! sum_i w_i ln N(x_i | mu, Sigma) = -W/2 (d ln 2 pi + ln |Sigma|) - 1/2 tr(Sigma^-1 M),
//! M = O - S mu^T - mu S^T + W mu mu^T
//! ```
//!
//! and they merge across sources under weights exactly as the outcome counts do.
//! Wall-contact displacements are left out: they tell of the wall, not of the terrain.

use crate::model::{Displacement, RamError, RamSpec};
use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

/// The dimension `d` of a relocation.
pub const RELOCATION_DIM: usize = 3;

/// The weighted moments `(W, S, O)` of one state-action's displacements (`O` stored as its
/// six upper-triangular entries `xx, xy, xt, yy, yt, tt`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Moments {
    /// `W = sum w_i`.
    pub weight: f64,
    /// `S = sum w_i x_i`.
    pub sum: [f64; 3],
    /// `O = sum w_i x_i x_i^T`, upper triangle row by row.
    pub outer: [f64; 6],
}

impl Moments {
    /// Adds one displacement `x` with weight `w`.
    pub fn add(&mut self, x: [f64; 3], w: f64) {
        self.weight += w;
        let mut k = 0;
        for i in 0..3 {
            self.sum[i] += w * x[i];
            for j in i..3 {
                self.outer[k] += w * x[i] * x[j];
                k += 1;
            }
        }
    }

    /// `self <- self + w other`.
    pub fn add_weighted(&mut self, other: &Moments, w: f64) {
        self.weight += w * other.weight;
        for (a, b) in self.sum.iter_mut().zip(&other.sum) {
            *a += w * b;
        }
        for (a, b) in self.outer.iter_mut().zip(&other.outer) {
            *a += w * b;
        }
    }

    /// `S` as a vector.
    pub fn sum_vector(&self) -> Vector3<f64> {
        Vector3::from(self.sum)
    }

    /// `O` as a symmetric matrix.
    pub fn outer_matrix(&self) -> Matrix3<f64> {
        let o = &self.outer;
        Matrix3::new(o[0], o[1], o[2], o[1], o[3], o[4], o[2], o[4], o[5])
    }

    /// The scatter about the mean, `O - S S^T / W` (zero without weight).
    pub fn scatter(&self) -> Matrix3<f64> {
        if self.weight <= 0.0 {
            return Matrix3::zeros();
        }
        let s = self.sum_vector();
        self.outer_matrix() - s * s.transpose() / self.weight
    }

    /// The weighted mean `S / W` (`None` without weight).
    pub fn mean(&self) -> Option<Vector3<f64>> {
        (self.weight > 0.0).then(|| self.sum_vector() / self.weight)
    }

    /// `M = O - S mu^T - mu S^T + W mu mu^T`: the scatter about `mu` (module docs).
    pub fn scatter_about(&self, mu: &Vector3<f64>) -> Matrix3<f64> {
        let s = self.sum_vector();
        self.outer_matrix() - s * mu.transpose() - mu * s.transpose()
            + mu * mu.transpose() * self.weight
    }
}

/// A dense `S x A` table of [`Moments`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MomentTable {
    n_actions: usize,
    m: Vec<Moments>,
}

impl MomentTable {
    /// Whether it has one entry per `(s, a)` of `spec`.
    pub fn has_shape(&self, spec: RamSpec) -> bool {
        self.n_actions == spec.n_actions && self.m.len() == spec.n_states * spec.n_actions
    }

    /// The first entry that is not finite, if any.
    pub fn first_not_finite(&self) -> Option<f64> {
        self.m
            .iter()
            .flat_map(|m| std::iter::once(m.weight).chain(m.sum).chain(m.outer))
            .find(|v| !v.is_finite())
    }

    /// An all-zero table for `spec`.
    pub fn new(spec: RamSpec) -> Self {
        MomentTable {
            n_actions: spec.n_actions,
            m: vec![Moments::default(); spec.n_states * spec.n_actions],
        }
    }

    /// The moments of `(s, a)`.
    #[inline]
    pub fn get(&self, s: usize, a: usize) -> &Moments {
        &self.m[s * self.n_actions + a]
    }

    /// The moments of every action of `s`.
    pub fn state(&self, s: usize) -> &[Moments] {
        &self.m[s * self.n_actions..(s + 1) * self.n_actions]
    }

    /// Folds a displacement of `(s, a)` with weight `w`, unless it is not terrain evidence
    /// ([`Displacement::is_terrain_evidence`]: a wall contact, or off its start cell).
    /// Indices were checked by the caller ([`crate::model::CountTable::observe`]).
    pub fn observe(&mut self, s: usize, a: usize, d: &Displacement, w: f64) {
        if !d.is_terrain_evidence() {
            return;
        }
        let x = d.components().map(f64::from);
        self.m[s * self.n_actions + a].add(x, w);
    }

    /// Adds `w m` to the moments of `(s, a)` (indices checked by the caller).
    pub fn add_to(&mut self, s: usize, a: usize, m: &Moments, w: f64) {
        self.m[s * self.n_actions + a].add_weighted(m, w);
    }

    /// `self <- self + w other` (same shape, checked by the caller).
    pub fn add_weighted(&mut self, other: &MomentTable, w: f64) {
        for (a, b) in self.m.iter_mut().zip(&other.m) {
            a.add_weighted(b, w);
        }
    }

    /// `self <- sum_sa scale_sa self_sa + w other_sa` with one scale per state-action (the
    /// sim-to-real rule applies to the moments the scale it applies to the counts).
    pub fn merge_scaled(
        &self,
        scales: &[f64],
        other: &MomentTable,
        w: f64,
    ) -> Result<MomentTable, RamError> {
        if scales.len() != self.m.len() || other.m.len() != self.m.len() {
            return Err(RamError::ShapeMismatch {
                expected: format!("{} state-actions", self.m.len()),
                got: format!("{} scales, {} moments", scales.len(), other.m.len()),
            });
        }
        let mut out = MomentTable {
            n_actions: self.n_actions,
            m: vec![Moments::default(); self.m.len()],
        };
        for (((o, a), b), &c) in out.m.iter_mut().zip(&self.m).zip(&other.m).zip(scales) {
            o.add_weighted(a, c);
            o.add_weighted(b, w);
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn moments_give_the_mean_and_scatter_of_their_samples() {
        let xs = [[0.1, -0.02, 0.3], [0.3, 0.02, -0.1], [0.2, 0.0, 0.1]];
        let mut m = Moments::default();
        for x in xs {
            m.add(x, 2.0);
        }
        assert_eq!(m.weight, 6.0);
        let mean = m.mean().unwrap();
        assert!((mean - Vector3::new(0.2, 0.0, 0.1)).norm() < 1e-12);
        // Scatter by hand: sum_i w (x_i - mean)(x_i - mean)^T.
        let mut want = Matrix3::zeros();
        for x in xs {
            let d = Vector3::from(x) - mean;
            want += d * d.transpose() * 2.0;
        }
        assert!((m.scatter() - want).norm() < 1e-12);
        assert!((m.scatter_about(&mean) - want).norm() < 1e-12);
    }

    #[test]
    fn wall_contacts_and_off_cell_relocations_stay_out_of_the_moments() {
        let spec = RamSpec::new(2, 2, 3);
        let mut t = MomentTable::new(spec);
        let d = Displacement {
            forward_m: 0.1,
            ..Default::default()
        };
        t.observe(1, 1, &d, 1.0);
        t.observe(
            1,
            1,
            &Displacement {
                wall_contact: true,
                ..d
            },
            1.0,
        );
        t.observe(
            1,
            1,
            &Displacement {
                off_cell: true,
                ..d
            },
            1.0,
        );
        assert_eq!(t.get(1, 1).weight, 1.0);
        assert_eq!(t.get(0, 1).weight, 0.0);
    }
}
