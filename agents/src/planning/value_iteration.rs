//! Value iteration over a relocation action model, with the soft Rmax backup and an optional
//! per-pair exploration bonus ([`Optimism`]).
//!
//! For a learned outcome law `P(o | s, a)`, a known-ness `c_sa` in `[0, 1]` and a bonus
//! `b_sa >= 0` (Eq. Q):
//!
//! ```text
//! Q(s, a) = c_sa * sum_o P(o | s, a) [ r(eta(s, o)) + b_sa + gamma * V(eta(s, o)) ]
//!         + (1 - c_sa) * R_max / (1 - gamma)
//! V(s)    = max_a Q(s, a),        V(s) = 0 for terminal s
//! ```
//!
//! `c_sa = 1, b = 0` everywhere is exact planning on the given model; `c_sa` in `{0, 1}` with
//! `b = 0` is Rmax (the fictitious `R_max` state); `c_sa = 1` with a bonus is exploration
//! valued on the model itself (`docs/exploration.md`). Since `sum_o P = 1`, the bonus term
//! is `b_sa` added to the pair's expected backup.
//! Sweeps are Gauss-Seidel (in place, states in index order) and warm-start from the caller's
//! values; they stop when the largest change of a sweep falls below `tolerance`.

use crate::model::Task;
use crate::model::{ActionId, Ram, RamSpec};
use serde::{Deserialize, Serialize};

/// Stopping rule of value iteration.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ValueIteration {
    /// Stop when `max_s |V_new(s) - V_old(s)| < tolerance`.
    pub tolerance: f64,
    /// Never run more sweeps than this.
    pub max_sweeps: usize,
}

impl Default for ValueIteration {
    /// `1e-6` and 10,000 sweeps: tight enough that policies are exact on the benchmarks.
    fn default() -> Self {
        ValueIteration {
            tolerance: 1e-6,
            max_sweeps: 10_000,
        }
    }
}

/// The backup structure of one environment, precomputed once: for every `(s, o)` the target
/// state `eta(s, o)`, the reward `r(eta(s, o))` and the continuation `gamma` (0 into a
/// terminal state).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Backup {
    spec: RamSpec,
    target: Vec<u32>,
    reward: Vec<f64>,
    continuation: Vec<f64>,
    terminal: Vec<bool>,
    r_max: f64,
    optimistic: f64,
}

/// The optimism a plan is made with: the known-ness `c_sa` and the bonus `b_sa` of Eq. Q,
/// both `S x A` (`None`: `c = 1`, `b = 0`).
#[derive(Debug, Clone, Copy, Default)]
pub struct Optimism<'a> {
    /// `c_sa`: below 1 the pair is (partly) valued as the fictitious `R_max` state.
    pub known: Option<&'a [f64]>,
    /// `b_sa`: a per-step reward for exploring the pair, backed up on the model.
    pub bonus: Option<&'a [f64]>,
}

impl<'a> Optimism<'a> {
    /// Exact planning on the model: `c = 1`, `b = 0`.
    pub const NONE: Optimism<'static> = Optimism {
        known: None,
        bonus: None,
    };

    /// Rmax: unknown pairs are valued `R_max / (1 - gamma)`.
    pub fn rmax(known: &'a [f64]) -> Self {
        Optimism {
            known: Some(known),
            bonus: None,
        }
    }

    /// Every pair on the model, with bonus `b_sa`.
    pub fn bonus(bonus: &'a [f64]) -> Self {
        Optimism {
            known: None,
            bonus: Some(bonus),
        }
    }
}

/// The result of a planning call.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PlanStats {
    /// Sweeps run.
    pub sweeps: usize,
    /// The last sweep's largest value change.
    pub residual: f64,
}

impl Backup {
    /// Precomputes the tables for `ram` under `task` (validated by [`crate::model::EnvSpec::new`]).
    pub fn new(ram: &Ram, task: &Task) -> Self {
        let spec = *ram.spec();
        let h = spec.n_outcomes;
        let mut target = Vec::with_capacity(spec.n_states * h);
        let mut reward = Vec::with_capacity(spec.n_states * h);
        let mut continuation = Vec::with_capacity(spec.n_states * h);
        for s in 0..spec.n_states {
            for o in 0..h {
                let t = ram.eta_unchecked(s, o);
                target.push(t as u32);
                reward.push(task.reward(t));
                continuation.push(if task.terminal[t] { 0.0 } else { task.gamma });
            }
        }
        Backup {
            spec,
            target,
            reward,
            continuation,
            terminal: task.terminal.clone(),
            r_max: task.r_max(),
            optimistic: task.r_max() / (1.0 - task.gamma),
        }
    }

    /// The sizes.
    pub fn spec(&self) -> &RamSpec {
        &self.spec
    }

    /// The largest reward `R_max`.
    pub fn r_max(&self) -> f64 {
        self.r_max
    }

    /// The Rmax value `R_max / (1 - gamma)` of an unknown pair.
    pub fn optimistic_value(&self) -> f64 {
        self.optimistic
    }

    /// `Q(s, a)` of Eq. Q, for a probability row `p = P(. | s, a)`, known-ness `known` and
    /// bonus `bonus`.
    #[inline]
    pub fn q(&self, s: usize, p: &[f64], known: f64, bonus: f64, values: &[f64]) -> f64 {
        let base = s * self.spec.n_outcomes;
        let mut e = 0.0;
        for (o, &po) in p.iter().enumerate() {
            let i = base + o;
            e += po * (self.reward[i] + self.continuation[i] * values[self.target[i] as usize]);
        }
        known * (e + bonus) + (1.0 - known) * self.optimistic
    }

    /// Runs value iteration in place. `probs` is the `S x A x H` outcome law, `optimism` the
    /// known-ness and bonus of Eq. Q. Writes `values` and the greedy `policy` (ties go to the
    /// lowest action index, so results are deterministic).
    pub fn solve(
        &self,
        vi: &ValueIteration,
        probs: &[f64],
        optimism: Optimism<'_>,
        values: &mut [f64],
        policy: &mut [ActionId],
    ) -> PlanStats {
        let (na, h) = (self.spec.n_actions, self.spec.n_outcomes);
        let mut stats = PlanStats {
            sweeps: 0,
            residual: 0.0,
        };
        while stats.sweeps < vi.max_sweeps {
            stats.sweeps += 1;
            let mut residual: f64 = 0.0;
            for s in 0..self.spec.n_states {
                if self.terminal[s] {
                    values[s] = 0.0;
                    continue;
                }
                let (v, _) = self.best(s, na, h, probs, optimism, values);
                residual = residual.max((v - values[s]).abs());
                values[s] = v;
            }
            stats.residual = residual;
            if residual < vi.tolerance {
                break;
            }
        }
        for (s, a) in policy.iter_mut().enumerate() {
            *a = if self.terminal[s] {
                0
            } else {
                self.best(s, na, h, probs, optimism, values).1
            };
        }
        stats
    }

    fn best(
        &self,
        s: usize,
        na: usize,
        h: usize,
        probs: &[f64],
        optimism: Optimism<'_>,
        values: &[f64],
    ) -> (f64, ActionId) {
        let mut best = (f64::NEG_INFINITY, 0);
        for a in 0..na {
            let sa = s * na + a;
            let c = optimism.known.map_or(1.0, |k| k[sa]);
            let b = optimism.bonus.map_or(0.0, |b| b[sa]);
            let q = self.q(s, &probs[sa * h..(sa + 1) * h], c, b, values);
            if q > best.0 {
                best = (q, a as ActionId);
            }
        }
        best
    }

    /// Exact evaluation of a fixed `policy` on the model `probs` (fully known), to `vi`'s
    /// tolerance: `V(s) = sum_o P(o | s, pi(s)) [r + gamma V(eta(s, o))]`.
    pub fn evaluate(&self, vi: &ValueIteration, probs: &[f64], policy: &[ActionId]) -> Vec<f64> {
        let (na, h) = (self.spec.n_actions, self.spec.n_outcomes);
        let mut values = vec![0.0; self.spec.n_states];
        for _ in 0..vi.max_sweeps {
            let mut residual: f64 = 0.0;
            for s in 0..self.spec.n_states {
                if self.terminal[s] {
                    continue;
                }
                let sa = s * na + policy[s] as usize;
                let v = self.q(s, &probs[sa * h..(sa + 1) * h], 1.0, 0.0, &values);
                residual = residual.max((v - values[s]).abs());
                values[s] = v;
            }
            if residual < vi.tolerance {
                break;
            }
        }
        values
    }
}
