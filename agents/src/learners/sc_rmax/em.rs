//! SC-Rmax's EM over sites: the E-step (Eq. 3) with either outcome likelihood, the damped
//! M-step, and the per-site statistics both read. The formulas are in the module docs of
//! [`super`].

use super::{OutcomeLikelihood, ScRmax};
use crate::clustering::{ln_marginal, mean_gap};
use crate::learners::TypeEvidence;
use crate::model::Moments;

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
        let per_state = self.counts.spec().n_actions * self.counts.spec().n_outcomes;
        self.members[g]
            .iter()
            .map(|&s| {
                let s = s as usize;
                self.counts.as_slice()[s * per_state..(s + 1) * per_state]
                    .iter()
                    .sum::<f64>()
            })
            .sum()
    }

    /// The pooled data of `sites` per frame and action: outcome counts (`F x A x H`) and
    /// displacement moments (`F x A`).
    fn pooled_stats(&self, sites: impl Iterator<Item = usize>) -> (Vec<f64>, Vec<Moments>) {
        let spec = *self.counts.spec();
        let (nf, na, h) = (self.sites.n_frames(), spec.n_actions, spec.n_outcomes);
        let mut rows = vec![0.0; nf * na * h];
        let mut moments = vec![Moments::default(); nf * na];
        for g in sites {
            for &s in &self.members[g] {
                let (s, f) = (s as usize, self.sites.frame(s as usize));
                for a in 0..na {
                    rows[(f * na + a) * h..(f * na + a + 1) * h]
                        .iter_mut()
                        .zip(self.counts.row(s, a))
                        .for_each(|(r, c)| *r += c);
                    moments[f * na + a].add_weighted(self.counts.moments().get(s, a), 1.0);
                }
            }
        }
        (rows, moments)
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

    /// Replaces the laws by those of single sites (`centres[k]` for type `k`): the
    /// categorical law smoothed by `alpha0`, the Gaussian the posterior mode of its moments;
    /// a frame and action a centre has no data for takes the law pooled over every visited
    /// site. Used to seed a restart ([`ScRmax::restart`]).
    pub(super) fn seed_laws(&mut self, centres: &[usize]) {
        let spec = *self.counts.spec();
        let (nf, na, h) = (self.sites.n_frames(), spec.n_actions, spec.n_outcomes);
        let alpha = self.cfg.alpha0;
        let visited: Vec<usize> = (0..self.sites.n_sites())
            .filter(|&g| self.site_total(g) > 0.0)
            .collect();
        let (all_rows, all_moments) = self.pooled_stats(visited.iter().copied());
        let smooth = |row: &[f64]| -> Vec<f64> {
            let z: f64 = row.iter().sum::<f64>() + alpha * h as f64;
            row.iter().map(|c| (c + alpha) / z).collect()
        };
        for (k, &c) in centres.iter().enumerate() {
            let (rows, moments) = self.pooled_stats(std::iter::once(c));
            for fa in 0..nf * na {
                let row = &rows[fa * h..(fa + 1) * h];
                let seen = row.iter().any(|&r| r > 0.0);
                let law = smooth(if seen {
                    row
                } else {
                    &all_rows[fa * h..(fa + 1) * h]
                });
                let i = k * nf * na + fa;
                self.theta[i * h..(i + 1) * h].copy_from_slice(&law);
                if let OutcomeLikelihood::Gaussian(prior) = &self.cfg.likelihood {
                    let m = if moments[fa].weight > 0.0 {
                        &moments[fa]
                    } else {
                        &all_moments[fa]
                    };
                    self.gauss[i] = prior.map_law(m);
                }
            }
        }
    }

    /// The dissimilarity of sites `g` and `h` for farthest-first seeding: the mean over the
    /// frames and actions both have data for of the L1 distance of their smoothed laws
    /// (categorical) or the squared distance of their mean relocations in units of the
    /// prior's spread (gaussian); 0 when they share none.
    pub(super) fn site_distance(&self, g: usize, h: usize) -> f64 {
        let spec = *self.counts.spec();
        let (nf, na, no) = (self.sites.n_frames(), spec.n_actions, spec.n_outcomes);
        let (rg, mg) = self.pooled_stats(std::iter::once(g));
        let (rh, mh) = self.pooled_stats(std::iter::once(h));
        let alpha = self.cfg.alpha0;
        let mut total = 0.0;
        let mut shared = 0usize;
        for fa in 0..nf * na {
            let d = match &self.cfg.likelihood {
                OutcomeLikelihood::Categorical => {
                    let (a, b) = (&rg[fa * no..(fa + 1) * no], &rh[fa * no..(fa + 1) * no]);
                    let (za, zb) = (a.iter().sum::<f64>(), b.iter().sum::<f64>());
                    if za == 0.0 || zb == 0.0 {
                        continue;
                    }
                    let (za, zb) = (za + alpha * no as f64, zb + alpha * no as f64);
                    a.iter()
                        .zip(b)
                        .map(|(x, y)| ((x + alpha) / za - (y + alpha) / zb).abs())
                        .sum::<f64>()
                }
                OutcomeLikelihood::Gaussian(prior) => {
                    let Some(gap) = mean_gap(&mg[fa], &mh[fa], &prior.scale) else {
                        continue;
                    };
                    gap
                }
            };
            total += d;
            shared += 1;
        }
        if shared == 0 {
            0.0
        } else {
            total / shared as f64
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
