//! The law SC-Rmax plans with, and what it knows of each pair: the mixture
//! `P(o | s, a)` over the coupled membership (Eq. 2 with Eq. S), each site's predictive
//! spread from its own membership, and the known-ness and bonus of every pair (Eq. B).

use super::argmax;
use super::neighbours;
use super::ScRmax;

impl ScRmax {
    /// `P(o | s, a) = sum_k lambda~_{g(s) k} theta_{k f(s) a o}` with the coupled membership
    /// of Eq. S, `spread_g` (the largest over the site's states, from the site's own
    /// `lambda`), `c_sa` and `b_sa` for every pair.
    pub(super) fn refresh_model(&mut self) {
        let spec = *self.counts.spec();
        let (kk, na, h) = (self.cfg.n_types, spec.n_actions, spec.n_outcomes);
        let per_state = na * h;
        let rule = self.cfg.exploration.rule(
            self.cfg.membership_threshold,
            self.cfg.m,
            self.planner.backup.r_max(),
        );
        self.evidence.iter_mut().for_each(|e| e.spread = 0.0);
        let coupled = neighbours::coupled_membership(
            &self.lambda,
            &self.neighbours,
            kk,
            self.cfg.neighbour_coupling,
            self.cfg.neighbour_sweeps,
        );
        for s in 0..spec.n_states {
            let (g, f) = (self.sites.site(s), self.sites.frame(s));
            let lam = &self.lambda[g * kk..(g + 1) * kk];
            let (theta, nf) = (&self.theta, self.sites.n_frames());
            let law = |k: usize| {
                let i = (k * nf + f) * per_state;
                &theta[i..i + per_state]
            };
            let mix = |weights: &[f64], p: &mut [f64]| {
                p.fill(0.0);
                for (k, &l) in weights.iter().enumerate() {
                    for (pp, t) in p.iter_mut().zip(law(k)) {
                        *pp += l * t;
                    }
                }
            };
            let p = self.tables.laws_mut(s);
            mix(lam, p);
            let mut spread: f64 = 0.0;
            for a in 0..na {
                let p_a = &p[a * h..(a + 1) * h];
                let mut pair = 0.0;
                for (k, &l) in lam.iter().enumerate() {
                    let t = &law(k)[a * h..(a + 1) * h];
                    pair += l * t.iter().zip(p_a).map(|(t, m)| (t - m).abs()).sum::<f64>();
                }
                spread = spread.max(pair);
            }
            // The planning law reads the coupled membership; the spread above, the site's own.
            let lam_coupled = &coupled[g * kk..(g + 1) * kk];
            if lam_coupled != lam {
                mix(lam_coupled, p);
            }
            let e = &mut self.evidence[g];
            e.spread = e.spread.max(spread);
        }
        // Eq. B3 opens once no visited state earns Eq. B1 or B2: a second pass then judges
        // every state again with the probe.
        let mut probing = false;
        loop {
            let mut phase_one_open = false;
            for s in 0..spec.n_states {
                let (g, f) = (self.sites.site(s), self.sites.frame(s));
                let k_map = argmax(&self.lambda[g * kk..(g + 1) * kk]) as usize;
                let i = self.kfa(k_map, f, 0);
                phase_one_open |= self.tables.judge_state(
                    &rule,
                    s,
                    (&self.evidence[g], k_map as u32),
                    &self.counts,
                    &self.effective[i..i + na],
                    probing,
                );
            }
            if probing || phase_one_open || !rule.probes() {
                break;
            }
            probing = true;
        }
    }
}
