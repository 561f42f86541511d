//! SC-Rmax: Rmax over a relocation action model whose state types are learned by EM
//! (the paper, Section III; Gasoto & Fu).
//!
//! ## Model
//! Every state `s` has a latent type `k` with prior `pi_k`; all samples of `s` share it. Type
//! `k`'s outcome model is a categorical `theta_ka = T_k(a)` over the `H` outcomes. The paper
//! writes it as a Gaussian `N(o | mu_ka, Sigma_ka)` with diagonal covariance; over a discrete
//! outcome index a Gaussian density means nothing, and the categorical is the exact analogue
//! (its mean is the one-hot expectation `mu_ka = theta_ka`, its covariance
//! `diag(theta) - theta theta^T` has the same diagonal the paper keeps). So Eq. 2 reads
//! `P(o | s, a) = sum_k lambda_sk theta_kao`.
//!
//! ## EM on the sufficient statistics `n_sao` (cost `O(S A H K)` a sweep, whatever the data size)
//! - E-step (Eq. 3, per state, in log space):
//!   `lambda_sk  ∝  pi_k prod_{a,o} theta_kao^{n_sao}`
//! - M-step with a Dirichlet pseudo-count `alpha0`:
//!   `theta_hat_kao = (alpha0 + sum_s lambda_sk n_sao) / (H alpha0 + sum_s lambda_sk n_sa)`,
//!   `pi_hat_k = (1 + sum_{s visited} lambda_sk) / (K + #visited)`.
//! - Online the M-step is damped: `Theta <- (1 - eta) Theta + eta Theta_hat` (the paper's
//!   "linear combination of new and old parameters"), so one surprising sample cannot flip a type.
//!
//! ## Known-ness and planning
//! - Membership confidence `conf_s = 1 - H(l_s) / ln K`, where `l_s` is the likelihood-only
//!   posterior (uniform prior). Using the likelihood rather than `lambda_s` means an unvisited
//!   state is never called known because the prior `pi` happens to be peaked.
//! - Novelty (Eq. N): the posterior, at even odds, of a fresh type against the `K` types,
//!   `nov_s = DM(n_s) / (DM(n_s) + (1/K) sum_k prod_{a,o} theta_kao^{n_sao})`, where
//!   `DM(n_s) = prod_a DM(n_sa. | alpha0)` is the Dirichlet-multinomial marginal
//!   ([`crate::clustering::ln_marginal`]).
//! - Predictive spread `spread_s = max_a sum_k lambda_sk |theta_ka - P(. | s, a)|_1`.
//! - Effective counts `N_ka = sum_s lambda_sk n_sa`; the type-action model is known when
//!   `N_ka >= m` (the same `m` as Rmax, from the L1/Chernoff bound of [`crate::learners::l1_known_threshold`]).
//! - `c_sa = [s identified] [N_{k*(s) a} >= m]` with `k*(s) = argmax_k lambda_sk`; what
//!   "identified" means and how unknown pairs are valued is [`crate::learners::Exploration`]:
//!   the paper's fictitious `R_max` state, or (the default) every pair on the model with a
//!   bonus ([`crate::planning::Optimism`]).
//!
//! Why thresholded (in `rmax-state`), not the soft product `conf_s sum_k lambda_sk [N_ka >= m]`: any doubt `1 - c`
//! keeps a bonus `(1 - c) R_max / (1 - gamma)`, which with `gamma = 0.95` outweighs the whole
//! task value as soon as `1 - c > (1 - gamma) V* / R_max` (about 0.6% on the grid). The soft
//! agent then revisits every state until its entropy is ~0, which costs more samples than it
//! saves. Thresholding the confidence is to membership what `n_sa >= m` is to counts in Rmax:
//! a state is known once its type is identified with confidence `tau` and that type's action
//! model is known. With `tau = 0.9` and `K = 3` the MAP type has posterior above ~0.98.

use crate::clustering::ln_marginal;
use crate::learners::{Exploration, Learner, PlanningTables, TypeEvidence, UpdateStats};
use crate::model::CountTable;
use crate::model::EnvSpec;
use crate::model::RamError;
use crate::model::Transition;
use crate::planning::Planner;
use crate::planning::ValueIteration;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

mod restart;

/// Hyperparameters of SC-Rmax.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ScRmaxConfig {
    /// Number of types `K`.
    pub n_types: usize,
    /// Known-ness threshold on effective type-action counts.
    pub m: f64,
    /// Dirichlet pseudo-count `alpha0` of the M-step. 0.5 (Jeffreys) keeps every `theta > 0`
    /// without swamping types that have little data.
    pub alpha0: f64,
    /// M-step damping `eta` in `(0, 1]`; 1 is plain (batch) EM.
    pub damping: f64,
    /// EM sweeps per [`Learner::update`].
    pub em_sweeps: usize,
    /// Membership threshold `tau` on `conf_s`: above it the state's type counts as identified.
    pub membership_threshold: f64,
    /// Every this many updates, refit by batch EM from a farthest-first initialisation and
    /// keep whichever of the two has the higher log-likelihood (0: never). EM is local; this
    /// is what pulls it out of a merge of two true types.
    pub restart_every: usize,
    /// Restarts seed their types only on states with at least this many samples (all
    /// visited states when fewer than `K` have that many): a state with one or two samples
    /// is a poor centre, its law is mostly the smoothing prior.
    pub restart_min_samples: f64,
    /// How unknown pairs are valued, and when a state's type is identified.
    pub exploration: Exploration,
    /// Seed of the initial `Theta` (it breaks the symmetry between types).
    pub seed: u64,
    /// Planning stopping rule.
    pub vi: ValueIteration,
}

impl ScRmaxConfig {
    /// Defaults for `n_types` types and threshold `m`: `alpha0 = 0.5`, `eta = 0.5`, `tau = 0.9`, one
    /// sweep per update (updates come every step online, so EM converges across steps), a
    /// restart test every 100 updates, seeded on states with at least 5 samples (about what
    /// identifying a state's type takes among the grid's laws), `model-bonus` exploration.
    pub fn new(n_types: usize, m: f64, seed: u64) -> Self {
        ScRmaxConfig {
            n_types,
            m,
            alpha0: 0.5,
            damping: 0.5,
            em_sweeps: 1,
            membership_threshold: 0.9,
            restart_every: 100,
            restart_min_samples: 5.0,
            exploration: Exploration::default(),
            seed,
            vi: ValueIteration::default(),
        }
    }
}

/// The SC-Rmax learner.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScRmax {
    cfg: ScRmaxConfig,
    counts: CountTable,
    /// `theta_kao`, `K x A x H`.
    theta: Vec<f64>,
    /// `pi_k`.
    pi: Vec<f64>,
    /// `lambda_sk`, `S x K`.
    lambda: Vec<f64>,
    /// `conf_s`, `nov_s` and `spread_s`.
    evidence: Vec<TypeEvidence>,
    /// `ln DM(n_s)` of Eq. N and the state total it was computed at (-1: stale). Counts only
    /// grow between replacements, so an unchanged total means unchanged counts, and an
    /// online update recomputes one state's log-Gamma sums instead of every state's.
    fresh_marginal: Vec<(f64, f64)>,
    /// `N_ka`, `K x A`.
    effective: Vec<f64>,
    /// `P(o | s, a)`, `c_sa`, `b_sa` and the held identifications.
    tables: PlanningTables,
    /// Log-likelihood of the counts after the last E-step.
    log_likelihood: f64,
    updates: usize,
    planner: Planner,
}

impl ScRmax {
    /// A fresh learner: `theta` drawn near uniform from `cfg.seed`, `pi` uniform.
    pub fn new(env: &EnvSpec, cfg: ScRmaxConfig) -> Result<Self, RamError> {
        if cfg.n_types == 0 {
            return Err(RamError::InvalidModel(
                "SC-Rmax needs at least one type".into(),
            ));
        }
        cfg.exploration.validate().map_err(RamError::InvalidModel)?;
        let valid = cfg.damping > 0.0
            && cfg.damping <= 1.0
            && cfg.alpha0 > 0.0
            && cfg.m.is_finite()
            && cfg.restart_min_samples.is_finite();
        if !valid {
            return Err(RamError::InvalidModel(format!(
                "SC-Rmax needs 0 < damping <= 1, alpha0 > 0, a finite m and restart minimum (got {}, {}, {}, {})",
                cfg.damping, cfg.alpha0, cfg.m, cfg.restart_min_samples
            )));
        }
        let spec = *env.ram.spec();
        let (k, na, h) = (cfg.n_types, spec.n_actions, spec.n_outcomes);
        let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
        let mut theta: Vec<f64> = (0..k * na * h).map(|_| 0.5 + rng.random::<f64>()).collect();
        for row in theta.chunks_mut(h) {
            let z: f64 = row.iter().sum();
            row.iter_mut().for_each(|t| *t /= z);
        }
        let pi = vec![1.0 / k as f64; k];
        let mut lambda = Vec::with_capacity(spec.n_states * k);
        for _ in 0..spec.n_states {
            lambda.extend_from_slice(&pi);
        }
        Ok(ScRmax {
            cfg,
            counts: CountTable::new(spec),
            theta,
            pi,
            lambda,
            evidence: vec![TypeEvidence::default(); spec.n_states],
            fresh_marginal: vec![(0.0, -1.0); spec.n_states],
            effective: vec![0.0; k * na],
            tables: PlanningTables::new(spec),
            log_likelihood: 0.0,
            updates: 0,
            planner: Planner::new(env, cfg.vi),
        })
    }

    /// The configuration.
    pub fn config(&self) -> &ScRmaxConfig {
        &self.cfg
    }

    /// The membership `lambda_s.` of state `s` (length `K`).
    pub fn membership(&self, s: usize) -> &[f64] {
        &self.lambda[s * self.cfg.n_types..(s + 1) * self.cfg.n_types]
    }

    /// The membership confidence `conf_s = 1 - H(l_s) / ln K`.
    pub fn confidence(&self, s: usize) -> f64 {
        self.evidence[s].confidence
    }

    /// What the learner knows about state `s`'s type: `conf_s`, `nov_s` (Eq. N), `spread_s`.
    pub fn evidence(&self, s: usize) -> TypeEvidence {
        self.evidence[s]
    }

    /// The outcome model `theta_ka.` of type `k` and action `a`.
    pub fn type_model(&self, k: usize, a: usize) -> &[f64] {
        let h = self.counts.spec().n_outcomes;
        let i = (k * self.counts.spec().n_actions + a) * h;
        &self.theta[i..i + h]
    }

    /// `ln p(D | Theta, pi) = sum_s ln sum_k pi_k prod_{a,o} theta_kao^{n_sao}` after the last E-step.
    pub fn log_likelihood(&self) -> f64 {
        self.log_likelihood
    }

    /// Runs EM sweeps with damping `eta` until the log-likelihood gains less than `tol`
    /// or `max_sweeps` ran; returns the sweeps run. Batch fitting uses `eta = 1`.
    pub fn fit(&mut self, damping: f64, max_sweeps: usize, tol: f64) -> usize {
        let mut last = f64::NEG_INFINITY;
        for i in 1..=max_sweeps {
            self.em_sweep(damping);
            if (self.log_likelihood - last).abs() < tol {
                return i;
            }
            last = self.log_likelihood;
        }
        max_sweeps
    }

    /// One E-step followed by one damped M-step (the module docs give the formulas).
    pub fn em_sweep(&mut self, damping: f64) {
        self.e_step();
        self.m_step(damping);
    }

    /// E-step (Eq. 3): `lambda_sk ∝ pi_k prod theta_kao^n_sao`, in log space; also `conf_s`
    /// and `nov_s` (Eq. N).
    fn e_step(&mut self) {
        let spec = *self.counts.spec();
        let (kk, per_state) = (self.cfg.n_types, spec.n_actions * spec.n_outcomes);
        let log_theta: Vec<f64> = self.theta.iter().map(|t| t.ln()).collect();
        let log_pi: Vec<f64> = self.pi.iter().map(|p| p.ln()).collect();
        let ln_k = (kk as f64).ln();
        let mut ll = vec![0.0; kk];
        let mut total_ll = 0.0;
        for s in 0..spec.n_states {
            let n = &self.counts.as_slice()[s * per_state..(s + 1) * per_state];
            let lam = &mut self.lambda[s * kk..(s + 1) * kk];
            if n.iter().all(|&c| c == 0.0) {
                lam.copy_from_slice(&self.pi);
                self.evidence[s] = TypeEvidence {
                    confidence: 0.0,
                    novelty: 1.0,
                    spread: 0.0,
                };
                continue;
            }
            for (k, l) in ll.iter_mut().enumerate() {
                let lt = &log_theta[k * per_state..(k + 1) * per_state];
                *l = n.iter().zip(lt).map(|(c, t)| c * t).sum();
            }
            // Likelihood-only posterior for the confidence and the novelty.
            let (entropy, ln_types) = softmax_entropy(&ll, lam);
            let total: f64 = n.iter().sum();
            let (cached, at) = self.fresh_marginal[s];
            let ln_fresh = if at == total {
                cached
            } else {
                let fresh = n
                    .chunks(spec.n_outcomes)
                    .filter(|row| row.iter().any(|&c| c > 0.0))
                    .map(|row| ln_marginal(row, self.cfg.alpha0))
                    .sum();
                self.fresh_marginal[s] = (fresh, total);
                fresh
            };
            let e = &mut self.evidence[s];
            e.confidence = if kk > 1 {
                (1.0 - entropy / ln_k).clamp(0.0, 1.0)
            } else {
                1.0
            };
            e.novelty = 1.0 / (1.0 + (ln_types - ln_k - ln_fresh).exp());
            for (l, lp) in ll.iter_mut().zip(&log_pi) {
                *l += lp;
            }
            let (_, lse) = softmax_entropy(&ll, lam);
            total_ll += lse;
        }
        self.log_likelihood = total_ll;
    }

    /// Damped M-step: `Theta <- (1 - eta) Theta + eta Theta_hat`; also `N_ka`.
    fn m_step(&mut self, damping: f64) {
        let spec = *self.counts.spec();
        let (kk, h) = (self.cfg.n_types, spec.n_outcomes);
        let per_state = spec.n_actions * h;
        let mut acc = vec![0.0; kk * per_state];
        let mut pi_acc = vec![1.0; kk];
        let mut visited = 0.0;
        for s in 0..spec.n_states {
            let n = &self.counts.as_slice()[s * per_state..(s + 1) * per_state];
            if n.iter().all(|&c| c == 0.0) {
                continue;
            }
            visited += 1.0;
            for k in 0..kk {
                let l = self.lambda[s * kk + k];
                pi_acc[k] += l;
                if l < 1e-12 {
                    continue;
                }
                for (a, c) in acc[k * per_state..(k + 1) * per_state].iter_mut().zip(n) {
                    *a += l * c;
                }
            }
        }
        for (ka, row) in acc.chunks(h).enumerate() {
            let n_ka: f64 = row.iter().sum();
            self.effective[ka] = n_ka;
            let z = h as f64 * self.cfg.alpha0 + n_ka;
            for (t, &c) in self.theta[ka * h..(ka + 1) * h].iter_mut().zip(row) {
                *t = (1.0 - damping) * *t + damping * (self.cfg.alpha0 + c) / z;
            }
        }
        let z = kk as f64 + visited;
        for (p, a) in self.pi.iter_mut().zip(&pi_acc) {
            *p = (1.0 - damping) * *p + damping * a / z;
        }
    }

    /// `P(o | s, a) = sum_k lambda_sk theta_kao`, `spread_s`, `c_sa` and `b_sa` for every pair.
    fn refresh_model(&mut self) {
        let spec = *self.counts.spec();
        let (kk, na, h) = (self.cfg.n_types, spec.n_actions, spec.n_outcomes);
        let per_state = na * h;
        let rule = self.cfg.exploration.rule(
            self.cfg.membership_threshold,
            self.cfg.m,
            self.planner.backup.r_max(),
        );
        for s in 0..spec.n_states {
            let lam = &self.lambda[s * kk..(s + 1) * kk];
            let p = self.tables.laws_mut(s);
            p.fill(0.0);
            for (k, &l) in lam.iter().enumerate() {
                for (pp, t) in p
                    .iter_mut()
                    .zip(&self.theta[k * per_state..(k + 1) * per_state])
                {
                    *pp += l * t;
                }
            }
            let mut spread: f64 = 0.0;
            for a in 0..na {
                let mix = &p[a * h..(a + 1) * h];
                let mut pair = 0.0;
                for (k, &l) in lam.iter().enumerate() {
                    let t = &self.theta[k * per_state + a * h..k * per_state + (a + 1) * h];
                    pair += l * t.iter().zip(mix).map(|(t, m)| (t - m).abs()).sum::<f64>();
                }
                spread = spread.max(pair);
            }
            self.evidence[s].spread = spread;
            let k_map = argmax(lam) as usize;
            self.tables.judge_state(
                &rule,
                s,
                &self.evidence[s],
                k_map as u32,
                &self.counts,
                &self.effective[k_map * na..(k_map + 1) * na],
            );
        }
    }
}

/// Writes `softmax(x)` into `out`; returns its entropy and `ln sum exp x`.
fn softmax_entropy(x: &[f64], out: &mut [f64]) -> (f64, f64) {
    let max = x.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    let mut z = 0.0;
    for (o, &v) in out.iter_mut().zip(x) {
        *o = (v - max).exp();
        z += *o;
    }
    let mut entropy = 0.0;
    for o in out.iter_mut() {
        *o /= z;
        if *o > 0.0 {
            entropy -= *o * o.ln();
        }
    }
    (entropy, max + z.ln())
}

impl Learner for ScRmax {
    fn name(&self) -> &'static str {
        "sc_rmax"
    }

    fn observe(&mut self, t: &Transition, weight: f64) -> Result<(), RamError> {
        self.counts.observe(t, weight)
    }

    fn observe_counts(&mut self, counts: &CountTable, weight: f64) -> Result<(), RamError> {
        self.counts.add_weighted(counts, weight)
    }

    fn replace_counts(&mut self, counts: CountTable) -> Result<(), RamError> {
        self.counts.spec().check_same(counts.spec())?;
        self.counts = counts;
        self.fresh_marginal.fill((0.0, -1.0));
        Ok(())
    }

    fn counts(&self) -> &CountTable {
        &self.counts
    }

    fn update(&mut self) -> UpdateStats {
        self.updates += 1;
        let mut em_sweeps = self.cfg.em_sweeps;
        if self.cfg.restart_every > 0 && self.updates.is_multiple_of(self.cfg.restart_every) {
            em_sweeps += self.restart();
        }
        for _ in 0..self.cfg.em_sweeps {
            self.em_sweep(self.cfg.damping);
        }
        self.refresh_model();
        let plan = self.tables.replan(&self.cfg.exploration, &mut self.planner);
        UpdateStats::after(em_sweeps, plan)
    }

    fn planner(&self) -> &Planner {
        &self.planner
    }

    fn known_pairs(&self) -> &[f64] {
        self.tables.known()
    }

    fn types(&self) -> Vec<u32> {
        self.lambda.chunks(self.cfg.n_types).map(argmax).collect()
    }

    fn n_types(&self) -> usize {
        self.cfg.n_types
    }

    fn outcome_probs(&self, s: usize, a: usize, out: &mut [f64]) {
        self.tables.outcome_probs(s, a, out)
    }
}

/// Index of the largest entry (the first on ties).
pub fn argmax(x: &[f64]) -> u32 {
    let mut best = 0;
    for (i, &v) in x.iter().enumerate() {
        if v > x[best] {
            best = i;
        }
    }
    best as u32
}
