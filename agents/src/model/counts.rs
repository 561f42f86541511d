//! Sufficient statistics of every learner: the count table `n[s][a][o]`, and beside it the
//! [`MomentTable`] of the continuous displacements of every `(s, a)` where transitions carry
//! one (the snake; the grid's stays empty).
//!
//! Counts are `f64` so that tables from several sources merge under per-source weights:
//! `n = sum_src w_src * n_src` (sim and real data are kept apart and merged this way).

use crate::model::MomentTable;
use crate::model::RamError;
use crate::model::RamSpec;
use crate::model::Transition;
use serde::{Deserialize, Serialize};

/// A dense `S x A x H` table of (possibly weighted) outcome counts, with the displacement
/// moments of the same transitions under the same weights.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CountTable {
    spec: RamSpec,
    n: Vec<f64>,
    total: f64,
    moments: MomentTable,
}

impl CountTable {
    /// An all-zero table.
    pub fn new(spec: RamSpec) -> Self {
        CountTable {
            spec,
            n: vec![0.0; spec.n_states * spec.n_actions * spec.n_outcomes],
            total: 0.0,
            moments: MomentTable::new(spec),
        }
    }

    /// Rebuilds a table from its flat `S x A x H` vector and its moments, checking the
    /// vector's length and values.
    pub fn from_parts(spec: RamSpec, n: Vec<f64>, moments: MomentTable) -> Result<Self, RamError> {
        let want = spec.n_states * spec.n_actions * spec.n_outcomes;
        if n.len() != want {
            return Err(RamError::ShapeMismatch {
                expected: spec.shape(),
                got: format!("{} entries", n.len()),
            });
        }
        if let Some(&v) = n.iter().find(|v| !v.is_finite()) {
            return Err(RamError::NotFinite {
                what: "count",
                value: v,
            });
        }
        if let Some(&v) = n.iter().find(|&&v| v < 0.0) {
            return Err(RamError::NegativeWeight(v));
        }
        let total = n.iter().sum();
        Ok(CountTable {
            spec,
            n,
            total,
            moments,
        })
    }

    /// A table from counts alone (no displacements).
    pub fn from_vec(spec: RamSpec, n: Vec<f64>) -> Result<Self, RamError> {
        Self::from_parts(spec, n, MomentTable::new(spec))
    }

    /// The displacement moments of every `(s, a)` (wall contacts left out).
    pub fn moments(&self) -> &MomentTable {
        &self.moments
    }

    /// The sizes.
    pub fn spec(&self) -> &RamSpec {
        &self.spec
    }

    /// The flat `S x A x H` counts.
    pub fn as_slice(&self) -> &[f64] {
        &self.n
    }

    /// Sum of all counts (the weighted number of samples).
    pub fn total(&self) -> f64 {
        self.total
    }

    /// `n[s][a][o]`.
    #[inline]
    pub fn get(&self, s: usize, a: usize, o: usize) -> f64 {
        self.n[self.spec.sao(s, a, o)]
    }

    /// The outcome counts of `(s, a)`.
    #[inline]
    pub fn row(&self, s: usize, a: usize) -> &[f64] {
        let i = self.spec.sao(s, a, 0);
        &self.n[i..i + self.spec.n_outcomes]
    }

    /// `n[s][a] = sum_o n[s][a][o]`.
    pub fn visits(&self, s: usize, a: usize) -> f64 {
        self.row(s, a).iter().sum()
    }

    /// Adds `weight` for one transition, after validating it.
    pub fn observe(&mut self, t: &Transition, weight: f64) -> Result<(), RamError> {
        t.validate(&self.spec)?;
        check_weight(weight)?;
        let i = self
            .spec
            .sao(t.state as usize, t.action as usize, t.outcome as usize);
        self.n[i] += weight;
        self.total += weight;
        if let Some(d) = &t.displacement {
            self.moments
                .observe(t.state as usize, t.action as usize, d, weight);
        }
        Ok(())
    }

    /// Adds `weight * other` to this table: `n <- n + w n_other`.
    pub fn add_weighted(&mut self, other: &CountTable, weight: f64) -> Result<(), RamError> {
        self.spec.check_same(&other.spec)?;
        check_weight(weight)?;
        for (a, b) in self.n.iter_mut().zip(&other.n) {
            *a += weight * b;
        }
        self.total += weight * other.total;
        self.moments.add_weighted(&other.moments, weight);
        Ok(())
    }

    /// The weighted merge `sum_src w_src n_src` of several same-shaped tables.
    pub fn merge_weighted(spec: RamSpec, sources: &[(&CountTable, f64)]) -> Result<Self, RamError> {
        let mut out = CountTable::new(spec);
        for (table, w) in sources {
            out.add_weighted(table, *w)?;
        }
        Ok(out)
    }
}

/// A weight must be finite and non-negative.
pub fn check_weight(weight: f64) -> Result<(), RamError> {
    if !weight.is_finite() {
        return Err(RamError::NotFinite {
            what: "weight",
            value: weight,
        });
    }
    if weight < 0.0 {
        return Err(RamError::NegativeWeight(weight));
    }
    Ok(())
}
