//! Rmax (Brafman & Tennenholtz 2002), the standard baseline.
//!
//! A pair `(s, a)` is known once `n_sa >= m`. Known pairs use the empirical outcome law
//! `P(o | s, a) = n_sao / n_sa` (from all their counts); unknown pairs are valued
//! `R_max / (1 - gamma)`. The classic schedule re-plans when the known set changes; that is
//! what [`Rmax::update`] does (with nothing newly known it returns at once).

use crate::learners::{Learner, UpdateStats};
use crate::model::CountTable;
use crate::model::EnvSpec;
use crate::model::RamError;
use crate::model::Transition;
use crate::planning::{normalise_row, Planner};
use crate::planning::{Optimism, ValueIteration};
use serde::{Deserialize, Serialize};

/// The Rmax learner.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Rmax {
    m: f64,
    counts: CountTable,
    known: Vec<f64>,
    probs: Vec<f64>,
    planner: Planner,
    dirty: bool,
}

impl Rmax {
    /// Rmax with known-ness threshold `m` (visits per state-action).
    pub fn new(env: &EnvSpec, m: f64, vi: ValueIteration) -> Self {
        let spec = *env.ram.spec();
        let h = spec.n_outcomes;
        Rmax {
            m,
            counts: CountTable::new(spec),
            known: vec![0.0; spec.n_states * spec.n_actions],
            probs: vec![1.0 / h as f64; spec.n_states * spec.n_actions * h],
            planner: Planner::new(env, vi),
            dirty: true,
        }
    }

    /// Whether `(s, a)` is known: `n_sa >= m`.
    pub fn is_known(&self, s: usize, a: usize) -> bool {
        self.counts.visits(s, a) >= self.m
    }

    fn refresh_known(&mut self) {
        let spec = *self.counts.spec();
        for s in 0..spec.n_states {
            for a in 0..spec.n_actions {
                let k = if self.is_known(s, a) { 1.0 } else { 0.0 };
                let sa = spec.sa(s, a);
                if k != self.known[sa] {
                    self.known[sa] = k;
                    self.dirty = true;
                }
            }
        }
    }
}

impl Learner for Rmax {
    fn name(&self) -> &'static str {
        "rmax"
    }

    fn observe(&mut self, t: &Transition, weight: f64) -> Result<(), RamError> {
        self.counts.observe(t, weight)?;
        let (s, a) = (t.state as usize, t.action as usize);
        let sa = self.counts.spec().sa(s, a);
        if self.known[sa] == 0.0 && self.is_known(s, a) {
            self.known[sa] = 1.0;
            self.dirty = true;
        }
        Ok(())
    }

    fn observe_counts(&mut self, counts: &CountTable, weight: f64) -> Result<(), RamError> {
        self.counts.add_weighted(counts, weight)?;
        self.refresh_known();
        Ok(())
    }

    fn replace_counts(&mut self, counts: CountTable) -> Result<(), RamError> {
        self.counts.spec().check_same(counts.spec())?;
        self.counts = counts;
        self.refresh_known();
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
        let h = spec.n_outcomes;
        for sa in 0..spec.n_states * spec.n_actions {
            let (s, a) = (sa / spec.n_actions, sa % spec.n_actions);
            normalise_row(self.counts.row(s, a), &mut self.probs[sa * h..(sa + 1) * h]);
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
        vec![0; self.counts.spec().n_states]
    }

    fn n_types(&self) -> usize {
        1
    }

    fn outcome_probs(&self, s: usize, a: usize, out: &mut [f64]) {
        normalise_row(self.counts.row(s, a), out);
    }
}
