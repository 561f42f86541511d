//! SC-Rmax's EM over sites: the E-step (Eq. 3) with either outcome likelihood, the damped
//! M-step, and the per-site statistics both read. The formulas are in the module docs of
//! [`super`].

use super::{OutcomeLikelihood, ScRmax};
use crate::clustering::{law_distance, ln_marginal, relocation_distance, state_total};
use crate::learners::TypeEvidence;
use crate::model::{CountTable, Moments};

impl ScRmax {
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

    /// One E-step followed by one damped M-step.
    pub fn em_sweep(&mut self, damping: f64) {
        self.e_step();
        self.m_step(damping);
    }

    /// The total count of site `g` (over its states).
    pub(super) fn site_total(&self, g: usize) -> f64 {
        self.members[g]
            .iter()
            .map(|&s| state_total(&self.counts, s as usize))
            .sum()
    }

    /// `ll_sk` of every type for state `s` (module docs): its data's log-likelihood under
    /// type `k`'s laws in the state's frame.
    fn state_log_likelihoods(&self, s: usize, log_theta: &[f64], out: &mut [f64]) {
        let spec = *self.counts.spec();
        let (na, h) = (spec.n_actions, spec.n_outcomes);
        let f = self.sites.frame(s);
        match self.cfg.likelihood {
            OutcomeLikelihood::Categorical => {
                let n = &self.counts.as_slice()[s * na * h..(s + 1) * na * h];
                for (k, l) in out.iter_mut().enumerate() {
                    let i = self.kfa(k, f, 0) * h;
                    let lt = &log_theta[i..i + na * h];
                    *l += n.iter().zip(lt).map(|(c, t)| c * t).sum::<f64>();
                }
            }
            OutcomeLikelihood::Gaussian(_) => {
                let moments = self.counts.moments().state(s);
                for (k, l) in out.iter_mut().enumerate() {
                    let laws = &self.gauss[self.kfa(k, f, 0)..self.kfa(k, f, 0) + na];
                    *l += laws
                        .iter()
                        .zip(moments)
                        .map(|(law, m)| law.ln_likelihood(m))
                        .sum::<f64>();
                }
            }
        }
    }

    /// The log-likelihood of site `g`'s data under a type of its own (Eq. N's fresh type):
    /// per state-action the Dirichlet-multinomial marginal of its counts, or the
    /// Normal-Inverse-Wishart marginal of its moments.
    fn fresh_log_marginal(&self, g: usize) -> f64 {
        let spec = *self.counts.spec();
        let mut total = 0.0;
        for &s in &self.members[g] {
            let s = s as usize;
            for a in 0..spec.n_actions {
                total += match &self.cfg.likelihood {
                    OutcomeLikelihood::Categorical => {
                        let row = self.counts.row(s, a);
                        if row.iter().any(|&c| c > 0.0) {
                            ln_marginal(row, self.cfg.alpha0)
                        } else {
                            0.0
                        }
                    }
                    OutcomeLikelihood::Gaussian(prior) => {
                        prior.ln_marginal(self.counts.moments().get(s, a))
                    }
                };
            }
        }
        total
    }

    /// E-step (Eq. 3): `lambda_gk ∝ pi_k exp(sum_{s in g} ll_sk)`, in log space; also
    /// `conf_g` and `nov_g` (Eq. N).
    pub(super) fn e_step(&mut self) {
        let kk = self.cfg.n_types;
        let log_theta: Vec<f64> = self.theta.iter().map(|t| t.ln()).collect();
        let log_pi: Vec<f64> = self.pi.iter().map(|p| p.ln()).collect();
        let ln_k = (kk as f64).ln();
        let mut ll = vec![0.0; kk];
        let mut total_ll = 0.0;
        for g in 0..self.sites.n_sites() {
            let total = self.site_total(g);
            if total == 0.0 {
                self.lambda[g * kk..(g + 1) * kk].copy_from_slice(&self.pi);
                self.evidence[g] = TypeEvidence {
                    confidence: 0.0,
                    novelty: 1.0,
                    spread: 0.0,
                };
                continue;
            }
            ll.fill(0.0);
            for &s in &self.members[g] {
                self.state_log_likelihoods(s as usize, &log_theta, &mut ll);
            }
            let (cached, at) = self.fresh_marginal[g];
            let ln_fresh = if at == total {
                cached
            } else {
                let fresh = self.fresh_log_marginal(g);
                self.fresh_marginal[g] = (fresh, total);
                fresh
            };
            // Likelihood-only posterior for the confidence and the novelty.
            let lam = &mut self.lambda[g * kk..(g + 1) * kk];
            let (entropy, ln_types) = softmax_entropy(&ll, lam);
            let e = &mut self.evidence[g];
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

    /// Damped M-step: `Theta <- (1 - eta) Theta + eta Theta_hat` (and the Gaussian laws'
    /// means and covariances alike); also `N_kfa`.
    pub(super) fn m_step(&mut self, damping: f64) {
        let spec = *self.counts.spec();
        let (kk, na, h) = (self.cfg.n_types, spec.n_actions, spec.n_outcomes);
        let mut acc = vec![0.0; self.theta.len()];
        let mut moments = vec![Moments::default(); self.gauss.len()];
        let mut pi_acc = vec![1.0; kk];
        let mut visited = 0.0;
        for g in 0..self.sites.n_sites() {
            if self.site_total(g) == 0.0 {
                continue;
            }
            visited += 1.0;
            for (k, p) in pi_acc.iter_mut().enumerate() {
                let l = self.lambda[g * kk + k];
                *p += l;
                if l < 1e-12 {
                    continue;
                }
                for &s in &self.members[g] {
                    let s = s as usize;
                    let i = self.kfa(k, self.sites.frame(s), 0);
                    let n = &self.counts.as_slice()[s * na * h..(s + 1) * na * h];
                    for (a, c) in acc[i * h..(i + na) * h].iter_mut().zip(n) {
                        *a += l * c;
                    }
                    if !moments.is_empty() {
                        let from = self.counts.moments().state(s);
                        for (m, x) in moments[i..i + na].iter_mut().zip(from) {
                            m.add_weighted(x, l);
                        }
                    }
                }
            }
        }
        for (kfa, row) in acc.chunks(h).enumerate() {
            let n_kfa: f64 = row.iter().sum();
            self.effective[kfa] = n_kfa;
            let z = h as f64 * self.cfg.alpha0 + n_kfa;
            for (t, &c) in self.theta[kfa * h..(kfa + 1) * h].iter_mut().zip(row) {
                *t = (1.0 - damping) * *t + damping * (self.cfg.alpha0 + c) / z;
            }
        }
        if let OutcomeLikelihood::Gaussian(prior) = &self.cfg.likelihood {
            for (law, m) in self.gauss.iter_mut().zip(&moments) {
                *law = law.blend(&prior.map_law(m), damping);
            }
        }
        let z = kk as f64 + visited;
        for (p, a) in self.pi.iter_mut().zip(&pi_acc) {
            *p = (1.0 - damping) * *p + damping * a / z;
        }
    }

    /// Replaces the laws by those of single sites (`centres[k]` for type `k`), read from
    /// the counts folded per site (`folded`, [`CountTable::fold_sites`]): the categorical
    /// law smoothed by `alpha0`, the Gaussian the posterior mode of its moments; a frame and
    /// action a centre has no data for takes the law pooled over every site. Used to seed a
    /// restart ([`ScRmax::restart`]).
    pub(super) fn seed_laws(&mut self, folded: &CountTable, centres: &[usize]) {
        let fa_count = folded.spec().n_actions;
        let pooled = |fa: usize| -> (Vec<f64>, Moments) {
            let mut row = vec![0.0; folded.spec().n_outcomes];
            let mut moments = Moments::default();
            for g in 0..folded.spec().n_states {
                row.iter_mut()
                    .zip(folded.row(g, fa))
                    .for_each(|(r, c)| *r += c);
                moments.add_weighted(folded.moments().get(g, fa), 1.0);
            }
            (row, moments)
        };
        let all: Vec<(Vec<f64>, Moments)> = (0..fa_count).map(pooled).collect();
        let smooth = |row: &[f64]| -> Vec<f64> {
            let z: f64 = row.iter().sum::<f64>() + self.cfg.alpha0 * row.len() as f64;
            row.iter().map(|c| (c + self.cfg.alpha0) / z).collect()
        };
        let h = folded.spec().n_outcomes;
        let mut theta = std::mem::take(&mut self.theta);
        for (k, &c) in centres.iter().enumerate() {
            for (fa, (all_row, all_moments)) in all.iter().enumerate() {
                let row = folded.row(c, fa);
                let seen = folded.visits(c, fa) > 0.0;
                let i = k * fa_count + fa;
                theta[i * h..(i + 1) * h].copy_from_slice(&smooth(if seen {
                    row
                } else {
                    all_row
                }));
                if let OutcomeLikelihood::Gaussian(prior) = &self.cfg.likelihood {
                    let m = folded.moments().get(c, fa);
                    self.gauss[i] = prior.map_law(if m.weight > 0.0 { m } else { all_moments });
                }
            }
        }
        self.theta = theta;
    }

    /// The dissimilarity of sites `g` and `h` for seeding a restart, on the counts folded per
    /// site: [`law_distance`] of their smoothed laws (categorical) or [`relocation_distance`]
    /// of their mean relocations in units of the prior's spread (gaussian), each the mean
    /// over the frames and actions both have data for.
    pub(super) fn site_distance(&self, folded: &CountTable, g: usize, h: usize) -> f64 {
        match &self.cfg.likelihood {
            OutcomeLikelihood::Categorical => law_distance(folded, g, h, self.cfg.alpha0),
            OutcomeLikelihood::Gaussian(prior) => relocation_distance(folded, g, h, &prior.scale),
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
