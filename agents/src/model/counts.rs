//! Sufficient statistics of every learner: the count table `n[s][a][o]`, and beside it the
//! [`MomentTable`] of the continuous displacements of every `(s, a)` where transitions carry
//! one (the snake; the grid's stays empty).
//!
//! Counts are `f64` so that tables from several sources merge under per-source weights:
//! `n = sum_src w_src * n_src` (sim and real data are kept apart and merged this way).

use crate::model::MomentTable;
use crate::model::RamError;
use crate::model::RamSpec;
use crate::model::Sites;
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
        let total = n.iter().sum();
        let table = CountTable {
            spec,
            n,
            total,
            moments,
        };
        table.check()?;
        Ok(table)
    }

    /// Checks a table read from elsewhere (a checkpoint): `S x A x H` counts, each finite
    /// and non-negative, whose sum is the stored total, and moments of `S x A` finite
    /// entries.
    pub fn check(&self) -> Result<(), RamError> {
        let spec = self.spec;
        let want = spec.n_states * spec.n_actions * spec.n_outcomes;
        if self.n.len() != want || !self.moments.has_shape(spec) {
            return Err(RamError::ShapeMismatch {
                expected: spec.shape(),
                got: format!("{} count entries", self.n.len()),
            });
        }
        let not_finite = |what, value: f64| Err(RamError::NotFinite { what, value });
        if let Some(&v) = self.n.iter().find(|v| !v.is_finite()) {
            return not_finite("count", v);
        }
        if let Some(&v) = self.n.iter().find(|&&v| v < 0.0) {
            return Err(RamError::NegativeWeight(v));
        }
        let sum: f64 = self.n.iter().sum();
        if (sum - self.total).abs() > 1e-9 * sum.max(1.0) {
            return not_finite("count total (disagrees with the counts)", self.total);
        }
        if let Some(v) = self.moments.first_not_finite() {
            return not_finite("displacement moment", v);
        }
        Ok(())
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

    /// The table of the sites: one row per site, one column per (frame, action) `f A + a`,
    /// each the sum over the site's states in that frame. What a clustering of sites reads
    /// ([`Sites`]); with one site per state and one frame it equals this table.
    pub fn fold_sites(&self, sites: &Sites) -> Result<CountTable, RamError> {
        if sites.n_states() != self.spec.n_states {
            return Err(RamError::ShapeMismatch {
                expected: format!("{} states", self.spec.n_states),
                got: format!("sites for {} states", sites.n_states()),
            });
        }
        let (na, h) = (self.spec.n_actions, self.spec.n_outcomes);
        let spec = RamSpec::new(sites.n_sites(), sites.n_frames() * na, h);
        let mut out = CountTable::new(spec);
        for s in 0..self.spec.n_states {
            let (g, f) = (sites.site(s), sites.frame(s));
            for a in 0..na {
                let i = spec.sao(g, f * na + a, 0);
                for (o, c) in out.n[i..i + h].iter_mut().zip(self.row(s, a)) {
                    *o += c;
                }
                out.moments
                    .add_to(g, f * na + a, self.moments.get(s, a), 1.0);
            }
        }
        out.total = self.total;
        Ok(out)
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::Displacement;

    #[test]
    fn a_table_read_from_elsewhere_is_checked() {
        let spec = RamSpec::new(2, 1, 2);
        let good = CountTable::from_vec(spec, vec![1.0, 2.0, 0.0, 3.0]).unwrap();
        assert!(good.check().is_ok());
        let broken = [
            CountTable {
                total: 7.0,
                ..good.clone()
            },
            CountTable {
                n: vec![1.0, 2.0, 0.0],
                ..good.clone()
            },
            CountTable {
                n: vec![1.0, f64::NAN, 0.0, 3.0],
                ..good.clone()
            },
            CountTable {
                moments: MomentTable::new(RamSpec {
                    n_states: 3,
                    ..spec
                }),
                ..good.clone()
            },
        ];
        for t in broken {
            assert!(t.check().is_err(), "{t:?}");
        }
        let mut moments = MomentTable::new(spec);
        let infinite = crate::model::Moments {
            weight: f64::INFINITY,
            ..Default::default()
        };
        moments.add_to(0, 0, &infinite, 1.0);
        let t = CountTable { moments, ..good };
        assert!(t.check().is_err());
    }

    #[test]
    fn folding_sums_each_sites_states_per_frame_and_keeps_a_per_state_table() {
        let spec = RamSpec::new(4, 2, 3);
        let mut t = CountTable::new(spec);
        let d = Displacement {
            forward_m: 0.2,
            ..Default::default()
        };
        for (s, a, o) in [(0, 1, 2), (1, 1, 2), (2, 0, 0), (3, 1, 1), (3, 1, 1)] {
            let tr = Transition {
                displacement: Some(d),
                ..Transition::discrete(s, a, o, 0.0)
            };
            t.observe(&tr, 1.0).unwrap();
        }
        assert_eq!(t.fold_sites(&Sites::per_state(4)).unwrap(), t);
        // Sites {0, 1} and {2, 3}; states 0 and 2 in frame 0, 1 and 3 in frame 1.
        let sites = Sites::new(vec![0, 0, 1, 1], vec![0, 1, 0, 1]).unwrap();
        let f = t.fold_sites(&sites).unwrap();
        assert_eq!(f.spec().n_actions, 4);
        assert_eq!(f.row(0, 1), &[0.0, 0.0, 1.0]); // state 0, frame 0, action 1
        assert_eq!(f.row(0, 3), &[0.0, 0.0, 1.0]); // state 1, frame 1, action 1
        assert_eq!(f.row(1, 3), &[0.0, 2.0, 0.0]); // state 3, frame 1, action 1
        assert_eq!(f.moments().get(1, 3).weight, 2.0);
        assert_eq!(f.total(), t.total());
        assert!(t.fold_sites(&Sites::per_state(3)).is_err());
    }
}
