//! RAM-Rmax with the true types given (Leffler et al. 2007): the oracle, the floor that no
//! type-learner can beat.
//!
//! Counts are pooled per type: `N_kao = sum_{s : beta(s) = k} n_sao`. The pair `(k, a)` is
//! known once `N_ka >= m`, and then every state of type `k` uses
//! `P(o | s, a) = N_kao / N_ka`. Re-plans when the known set changes, like [`crate::learners::Rmax`].

use crate::learners::{Learner, UpdateStats};
use crate::model::CountTable;
use crate::model::EnvSpec;
use crate::model::RamError;
use crate::model::Transition;
use crate::planning::{normalise_row, Planner};
use crate::planning::{Optimism, ValueIteration};
use serde::{Deserialize, Serialize};

/// The known-type oracle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RamRmax {
    m: f64,
    types: Vec<u32>,
    n_types: usize,
    counts: CountTable,
    /// `N_kao`, `K x A x H`.
    pooled: Vec<f64>,
    known_type: Vec<bool>,
    known: Vec<f64>,
    probs: Vec<f64>,
    planner: Planner,
    dirty: bool,
}

impl RamRmax {
    /// The oracle for the true type map `types` (one entry per state).
    pub fn new(
        env: &EnvSpec,
        types: Vec<u32>,
        m: f64,
        vi: ValueIteration,
    ) -> Result<Self, RamError> {
        let spec = *env.ram.spec();
        if types.len() != spec.n_states {
            return Err(RamError::ShapeMismatch {
                expected: format!("{} types", spec.n_states),
                got: format!("{}", types.len()),
            });
        }
        let n_types = types.iter().max().map_or(1, |&k| k as usize + 1);
        let (na, h) = (spec.n_actions, spec.n_outcomes);
        Ok(RamRmax {
            m,
            types,
            n_types,
            counts: CountTable::new(spec),
            pooled: vec![0.0; n_types * na * h],
            known_type: vec![false; n_types * na],
            known: vec![0.0; spec.n_states * na],
            probs: vec![1.0 / h as f64; spec.n_states * na * h],
            planner: Planner::new(env, vi),
            dirty: true,
        })
    }

    fn pooled_row(&self, k: usize, a: usize) -> &[f64] {
        let h = self.counts.spec().n_outcomes;
        let i = (k * self.counts.spec().n_actions + a) * h;
        &self.pooled[i..i + h]
    }

    fn repool(&mut self) {
        let spec = *self.counts.spec();
        self.pooled.fill(0.0);
        for s in 0..spec.n_states {
            let k = self.types[s] as usize;
            for a in 0..spec.n_actions {
                let base = (k * spec.n_actions + a) * spec.n_outcomes;
                for (o, &c) in self.counts.row(s, a).iter().enumerate() {
                    self.pooled[base + o] += c;
                }
            }
        }
        self.refresh_known();
    }

    fn refresh_known(&mut self) {
        for ka in 0..self.known_type.len() {
            let (k, a) = (
                ka / self.counts.spec().n_actions,
                ka % self.counts.spec().n_actions,
            );
            let now = self.pooled_row(k, a).iter().sum::<f64>() >= self.m;
            if now != self.known_type[ka] {
                self.known_type[ka] = now;
                self.dirty = true;
            }
        }
    }
}

impl Learner for RamRmax {
    fn name(&self) -> &'static str {
        "ram_rmax_oracle"
    }

    fn observe(&mut self, t: &Transition, weight: f64) -> Result<(), RamError> {
        self.counts.observe(t, weight)?;
        let spec = *self.counts.spec();
        let k = self.types[t.state as usize] as usize;
        self.pooled
            [(k * spec.n_actions + t.action as usize) * spec.n_outcomes + t.outcome as usize] +=
            weight;
        self.refresh_known();
        Ok(())
    }

    fn observe_counts(&mut self, counts: &CountTable, weight: f64) -> Result<(), RamError> {
        self.counts.add_weighted(counts, weight)?;
        self.repool();
        Ok(())
    }

    fn replace_counts(&mut self, counts: CountTable) -> Result<(), RamError> {
        self.counts.spec().check_same(counts.spec())?;
        self.counts = counts;
        self.repool();
        self.dirty = true;
        Ok(())
    }

    fn counts(&self) -> &CountTable {
        &self.counts
    }

    fn update(&mut self) -> UpdateStats {
        if !self.dirty {
            return UpdateStats::default();
        }
        self.dirty = false;
        let spec = *self.counts.spec();
        let (na, h) = (spec.n_actions, spec.n_outcomes);
        for s in 0..spec.n_states {
            let k = self.types[s] as usize;
            for a in 0..na {
                let sa = s * na + a;
                self.known[sa] = if self.known_type[k * na + a] {
                    1.0
                } else {
                    0.0
                };
                let row = &self.pooled[(k * na + a) * h..(k * na + a + 1) * h];
                normalise_row(row, &mut self.probs[sa * h..(sa + 1) * h]);
            }
        }
        UpdateStats::after(
            0,
            self.planner
                .replan(&self.probs, Optimism::rmax(&self.known)),
        )
    }

    fn planner(&self) -> &Planner {
        &self.planner
    }

    fn known_pairs(&self) -> &[f64] {
        &self.known
    }

    fn types(&self) -> Vec<u32> {
        self.types.clone()
    }

    fn n_types(&self) -> usize {
        self.n_types
    }

    fn outcome_probs(&self, s: usize, a: usize, out: &mut [f64]) {
        normalise_row(self.pooled_row(self.types[s] as usize, a), out);
    }
}
