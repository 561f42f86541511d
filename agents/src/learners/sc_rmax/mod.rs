//! SC-Rmax: Rmax over a relocation action model whose state types are learned by EM
//! (the paper, Section III; Gasoto & Fu).
//!
//! ## Model
//! Every site `g` ([`crate::model::Sites`]: a state on the grid, a cell on the snake) has a
//! latent type `k` with prior `pi_k`; all samples of its states share it. A state `s` of the
//! site sees the type's laws in its frame `f = f(s)` (the heading on the snake; the grid has
//! one frame). Planning uses the type's categorical `theta_kfa = T_k(a, f)` over the `H`
//! outcomes, so Eq. 2 reads `P(o | s, a) = sum_k lambda_{g(s) k} theta_{k f(s) a o}`.
//!
//! ## Two outcome likelihoods ([`OutcomeLikelihood`])
//! Which data tell the types apart:
//! - `categorical` (the grid): the outcome counts `n_sao` under `theta`. The paper writes the law
//!   as a Gaussian `N(o | mu_ka, Sigma_ka)`; over a discrete outcome index a density means
//!   nothing, and the categorical is the exact analogue (mean `theta_ka`, covariance
//!   `diag(theta) - theta theta^T` with the diagonal the paper keeps).
//! - `gaussian` (the snake): the continuous relocations `x = (forward, lateral, turn)` each
//!   transition carries, under a full-covariance Gaussian `N(x | mu_kfa, Sigma_kfa)` per type,
//!   frame and action (paper, Eq. 2–4; full, because the separability measurement found it
//!   separates carpet from slope 4.3 times faster than diagonal). Wall-contact transitions
//!   are in the counts but not in the moments ([`crate::model::MomentTable`]): they shape the
//!   planning law, never the type.
//!
//! Either way `theta` comes from the members' pooled categorical counts (the M-step below).
//! Planning on pooled counts rather than on the cell geometry applied to the continuous law:
//! which cell a relocation ends in depends on the sub-cell position, which the state hides,
//! and on walls; the pooled counts carry both as they were met, the geometry would need a
//! model of the sub-cell position it does not have.
//!
//! ## EM on the sufficient statistics `n_sao` (cost `O(S A H K)` a sweep, whatever the data size)
//! - E-step (Eq. 3, per state, in log space):
//!   `lambda_sk  ∝  pi_k prod_{a,o} theta_kao^{n_sao}`
//! - M-step with a Dirichlet pseudo-count `alpha0`:
//!   `theta_hat_kao = (alpha0 + sum_s lambda_sk n_sao) / (H alpha0 + sum_s lambda_sk n_sa)`,
//!   `pi_hat_k = (1 + sum_{s visited} lambda_sk) / (K + #visited)`.
//!
//! ## Known-ness and planning
//! Known-ness is judged per site (the state's `s` below reads "its site"), per pair per state.
//! - Membership confidence `conf_s = 1 - H(l_s) / ln K`, where `l_s` is the likelihood-only
//!   posterior (uniform prior). Using the likelihood rather than `lambda_s` means an unvisited
//!   state is never called known because the prior `pi` happens to be peaked.
//! - Novelty (Eq. N): the posterior, at even odds, of a fresh type against the `K` types,
//!   `nov_s = DM(n_s) / (DM(n_s) + (1/K) sum_k prod_{a,o} theta_kao^{n_sao})`, where
//!   `DM(n_s) = prod_a DM(n_sa. | alpha0)` is the Dirichlet-multinomial marginal
//!   ([`crate::clustering::ln_marginal`]); gaussian: the Normal-Inverse-Wishart marginal of
//!   each state-action's moments (Eq. NIW; exact while a site has one state per frame).
//! - Predictive spread `spread_s = max_a sum_k lambda_sk |theta_ka - P(. | s, a)|_1`.
//! - Effective counts `N_kfa = sum_{s: f(s) = f} lambda_{g(s) k} n_sa`; the type-action model is known when
//!   `N_kfa >= m` (the same `m` as Rmax, from the L1/Chernoff bound of [`crate::learners::l1_known_threshold`]).
//! - `c_sa = [s identified] [N_{k*(s) f(s) a} >= m]` with `k*(s) = argmax_k lambda_sk`; what
//!   "identified" means and how unknown pairs are valued is [`crate::learners::Exploration`]:
//!   the paper's fictitious `R_max` state, or (the default) every pair on the model with a
//!   bonus ([`crate::planning::Optimism`]).
//! - The planning law reads a coupled membership (Eq. S, `neighbours.rs`): types form
//!   contiguous regions, so `lambda~_gk ∝ lambda_gk exp(beta sum_{h ~ g} lambda~_hk)`, by
//!   mean-field sweeps from `lambda~ = lambda`, over the sites `h` an outcome of `g` leads to,
//!   and `P(o | s, a) = sum_k lambda~_{g(s) k} theta_{k f(s) a o}`. EM, `conf`, `nov` and
//!   `spread` read `lambda`, so the neighbours never make a site look identified. The
//!   Gaussian likelihood (the snake) plans without it ([`ScRmaxConfig::with_likelihood`]).
//!
//! Why thresholded (in `rmax-state`), not the soft product `conf_s sum_k lambda_sk [N_ka >= m]`: any doubt `1 - c`
//! keeps a bonus `(1 - c) R_max / (1 - gamma)`, which with `gamma = 0.95` outweighs the whole
//! task value as soon as `1 - c > (1 - gamma) V* / R_max` (about 0.6% on the grid). The soft
//! agent then revisits every state until its entropy is ~0, which costs more samples than it
//! saves. Thresholding the confidence is to membership what `n_sa >= m` is to counts in Rmax:
//! a state is known once its type is identified with confidence `tau` and that type's action
//! model is known. With `tau = 0.9` and `K = 3` the MAP type has posterior above ~0.98.

use crate::clustering::{GaussianLaw, NormalWishart};
use crate::learners::{Exploration, Learner, PlanningTables, TypeEvidence, UpdateStats};
use crate::model::CountTable;
use crate::model::EnvSpec;
use crate::model::RamError;
use crate::model::Sites;
use crate::model::StateId;
use crate::model::Transition;
use crate::planning::Planner;
use crate::planning::ValueIteration;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

mod em;
mod neighbours;
mod planning_law;
mod restart;

/// Which data tell SC-Rmax's types apart (module docs).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum OutcomeLikelihood {
    /// The outcome counts under each type's categorical law (the grid).
    Categorical,
    /// The continuous relocations under a full-covariance Gaussian per type, frame and
    /// action, with this conjugate prior (the snake).
    Gaussian(NormalWishart),
}

impl OutcomeLikelihood {
    /// Whether SC-Rmax may run the coherence probe (Eq. B3) on this likelihood: only on
    /// categorical outcomes, for which its `N_probe` was derived and measured.
    pub fn has_probe(&self) -> bool {
        matches!(self, OutcomeLikelihood::Categorical)
    }

    /// The Gaussian likelihood with the snake's prior: `mu_0 = 0`, `kappa_0 = 0.01` (the
    /// mean is the data's), `nu_0 = 5` pseudo-samples of spread 2 cm, 2 cm and 0.05 rad, about
    /// the within-terrain spread of one primitive's relocation the separability measurement
    /// found (its noise floor), so a type with a handful of samples is neither a spike nor
    /// flat.
    pub fn snake() -> Self {
        OutcomeLikelihood::Gaussian(NormalWishart {
            mean: [0.0; 3],
            kappa: 0.01,
            dof: 5.0,
            scale: [0.02, 0.02, 0.05],
        })
    }
}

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
    /// Seedings a restart fits, keeping the best: farthest-first, then k-means++ draws
    /// ([`crate::clustering::seeded_centres_by`]).
    pub restart_tries: usize,
    /// How unknown pairs are valued, and when a state's type is identified.
    pub exploration: Exploration,
    /// `beta` of Eq. S (module docs): the nats a neighbouring site's membership adds to the
    /// same type in the law a site is planned with; 0 plans on the site's own membership
    /// (the paper).
    pub neighbour_coupling: f64,
    /// The mean-field sweeps of Eq. S: how many sites away a neighbour's membership reaches.
    pub neighbour_sweeps: usize,
    /// Which data tell the types apart.
    pub likelihood: OutcomeLikelihood,
    /// Seed of the initial `Theta` (it breaks the symmetry between types).
    pub seed: u64,
    /// Planning stopping rule.
    pub vi: ValueIteration,
}

impl ScRmaxConfig {
    /// The same configuration with outcome likelihood `likelihood`. The Gaussian one (the
    /// snake's continuous relocations) differs in three ways:
    /// - It fits eight seedings per restart. Its per-site log-likelihoods grow with every
    ///   continuous sample, so EM's basins are narrow and one seeding is a poor bet (a
    ///   design choice; the gain is not yet measured, `docs/snake_types.md`).
    /// - It plans on each site's own membership, without Eq. S. On the snake the coupling
    ///   cut told K's final type-map ARI on the seeded-23 layout from 0.94 to 0.62 (`sim
    ///   --bin snake-types`, `docs/snake_types.md`).
    /// - It has no coherence probe (Eq. B3, [`OutcomeLikelihood::has_probe`]).
    pub fn with_likelihood(self, likelihood: OutcomeLikelihood) -> Self {
        let (restart_tries, neighbour_coupling) = match likelihood {
            OutcomeLikelihood::Categorical => (self.restart_tries, self.neighbour_coupling),
            OutcomeLikelihood::Gaussian(_) => (8, 0.0),
        };
        let exploration = if likelihood.has_probe() {
            self.exploration
        } else {
            self.exploration.without_probe()
        };
        ScRmaxConfig {
            likelihood,
            restart_tries,
            neighbour_coupling,
            exploration,
            ..self
        }
    }

    /// The same configuration with the coherence probe of Eq. B3 on
    /// ([`Exploration::probing`]): how `auto` gathers the evidence to tell close types apart.
    /// The Gaussian likelihood keeps no probe ([`Self::with_likelihood`]), whichever of the
    /// two is applied first.
    pub fn probing(self) -> Self {
        let exploration = if self.likelihood.has_probe() {
            self.exploration.probing()
        } else {
            self.exploration
        };
        ScRmaxConfig {
            exploration,
            ..self
        }
    }

    /// Defaults for `n_types` types and threshold `m`: `alpha0 = 0.5`, `eta = 0.5`, `tau = 0.9`, one
    /// sweep per update (updates come every step online, so EM converges across steps), a
    /// restart test every 100 updates, seeded on states with at least 5 samples (about what
    /// identifying a state's type takes among the grid's laws), `model-bonus` exploration,
    /// a neighbour coupling of one nat a neighbour over five mean-field sweeps (Eq. S;
    /// `docs/exploration.md` gives the sweep), the categorical likelihood.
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
            restart_tries: 1,
            exploration: Exploration::default(),
            neighbour_coupling: 1.0,
            neighbour_sweeps: 5,
            likelihood: OutcomeLikelihood::Categorical,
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
    /// Which states share a type, and their frames.
    sites: Sites,
    /// The states of each site.
    members: Vec<Vec<StateId>>,
    /// `theta_kfao`, `K x F x A x H`.
    theta: Vec<f64>,
    /// `N(mu_kfa, Sigma_kfa)`, `K x F x A` (empty with the categorical likelihood).
    gauss: Vec<GaussianLaw>,
    /// `pi_k`.
    pi: Vec<f64>,
    /// `lambda_gk`, `G x K`.
    lambda: Vec<f64>,
    /// `conf_g`, `nov_g` and `spread_g`.
    evidence: Vec<TypeEvidence>,
    /// The fresh-type marginal of Eq. N and the site total it was computed at (-1: stale).
    /// Counts only grow between replacements, so an unchanged total means unchanged data,
    /// and an online update recomputes one site's marginal instead of every site's.
    fresh_marginal: Vec<(f64, f64)>,
    /// `N_kfa`, `K x F x A`.
    effective: Vec<f64>,
    /// `P(o | s, a)`, `c_sa`, `b_sa` and the held identifications.
    tables: PlanningTables,
    /// Log-likelihood of the counts after the last E-step.
    log_likelihood: f64,
    updates: usize,
    planner: Planner,
    /// The sites each site's outcomes lead to (`h ~ g` of Eq. S).
    neighbours: Vec<Vec<u32>>,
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
        if let OutcomeLikelihood::Gaussian(prior) = &cfg.likelihood {
            prior.validate().map_err(RamError::InvalidModel)?;
        }
        let valid = cfg.damping > 0.0
            && cfg.damping <= 1.0
            && cfg.alpha0 > 0.0
            && cfg.m.is_finite()
            && cfg.restart_min_samples.is_finite()
            && cfg.restart_tries > 0
            && cfg.neighbour_coupling.is_finite()
            && cfg.neighbour_coupling >= 0.0;
        if !valid {
            return Err(RamError::InvalidModel(format!(
                "SC-Rmax needs 0 < damping <= 1, alpha0 > 0, a finite m and restart minimum, a restart try and a finite neighbour coupling >= 0 (got {}, {}, {}, {}, {}, {})",
                cfg.damping, cfg.alpha0, cfg.m, cfg.restart_min_samples, cfg.restart_tries, cfg.neighbour_coupling
            )));
        }
        let spec = *env.ram.spec();
        let sites = env.sites.clone();
        let neighbours = neighbours::site_neighbours(env, &sites);
        let (k, nf, na, h) = (
            cfg.n_types,
            sites.n_frames(),
            spec.n_actions,
            spec.n_outcomes,
        );
        let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
        let mut theta: Vec<f64> = (0..k * nf * na * h)
            .map(|_| 0.5 + rng.random::<f64>())
            .collect();
        for row in theta.chunks_mut(h) {
            let z: f64 = row.iter().sum();
            row.iter_mut().for_each(|t| *t /= z);
        }
        // Gaussian laws start at the prior's, their means jittered by a tenth of its spread.
        let gauss = match &cfg.likelihood {
            OutcomeLikelihood::Categorical => Vec::new(),
            OutcomeLikelihood::Gaussian(prior) => {
                let base = prior.map_law(&Default::default());
                (0..k * nf * na)
                    .map(|_| {
                        let jitter = nalgebra::Vector3::from(
                            prior.scale.map(|s| 0.1 * s * (rng.random::<f64>() - 0.5)),
                        );
                        GaussianLaw::new(base.mean + jitter, base.cov).expect("the prior's law")
                    })
                    .collect()
            }
        };
        let pi = vec![1.0 / k as f64; k];
        let n_sites = sites.n_sites();
        let mut lambda = Vec::with_capacity(n_sites * k);
        for _ in 0..n_sites {
            lambda.extend_from_slice(&pi);
        }
        Ok(ScRmax {
            cfg,
            counts: CountTable::new(spec),
            members: sites.members(),
            sites,
            theta,
            gauss,
            pi,
            lambda,
            evidence: vec![TypeEvidence::default(); n_sites],
            fresh_marginal: vec![(0.0, -1.0); n_sites],
            effective: vec![0.0; k * nf * na],
            tables: PlanningTables::new(spec),
            log_likelihood: 0.0,
            updates: 0,
            planner: Planner::new(env, cfg.vi),
            neighbours,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &ScRmaxConfig {
        &self.cfg
    }

    /// The membership `lambda_g.` of state `s`'s site `g` (length `K`).
    pub fn membership(&self, s: usize) -> &[f64] {
        let g = self.sites.site(s);
        &self.lambda[g * self.cfg.n_types..(g + 1) * self.cfg.n_types]
    }

    /// The most likely type of every site, `argmax_k lambda_gk` (a site without data: the
    /// largest `pi_k`).
    pub fn site_types(&self) -> Vec<u32> {
        self.lambda.chunks(self.cfg.n_types).map(argmax).collect()
    }

    /// The membership confidence `conf_g = 1 - H(l_g) / ln K` of state `s`'s site.
    pub fn confidence(&self, s: usize) -> f64 {
        self.evidence[self.sites.site(s)].confidence
    }

    /// The outcome model `theta_kfa.` of type `k` seen in frame `f`, action `a`.
    pub fn type_model(&self, k: usize, f: usize, a: usize) -> &[f64] {
        let h = self.counts.spec().n_outcomes;
        let i = self.kfa(k, f, a) * h;
        &self.theta[i..i + h]
    }

    /// The relocation law `N(mu_kfa, Sigma_kfa)` (`None` with the categorical likelihood).
    pub fn relocation_law(&self, k: usize, f: usize, a: usize) -> Option<&GaussianLaw> {
        self.gauss.get(self.kfa(k, f, a))
    }

    /// Flat index of `(k, f, a)` in a `K x F x A` table.
    #[inline]
    fn kfa(&self, k: usize, f: usize, a: usize) -> usize {
        (k * self.sites.n_frames() + f) * self.counts.spec().n_actions + a
    }

    /// `ln p(D | Theta, pi) = sum_g ln sum_k pi_k exp(sum_{s in g} ll_sk)` after the last E-step.
    pub fn log_likelihood(&self) -> f64 {
        self.log_likelihood
    }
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
        let site_types = self.site_types();
        (0..self.counts.spec().n_states)
            .map(|s| site_types[self.sites.site(s)])
            .collect()
    }

    fn n_types(&self) -> usize {
        self.cfg.n_types
    }

    fn outcome_probs(&self, s: usize, a: usize, out: &mut [f64]) {
        self.tables.outcome_probs(s, a, out)
    }

    /// `conf`, `nov` (Eq. N) and `spread` of state `s`'s site.
    fn type_evidence(&self, s: usize) -> Option<TypeEvidence> {
        Some(self.evidence[self.sites.site(s)])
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
