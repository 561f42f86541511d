//! SC-Rmax's EM restarts: a fresh batch fit from farthest-first types, adopted when it
//! explains the counts better, with the types renamed to keep their labels.

use super::{OutcomeLikelihood, ScRmax};
use crate::clustering::{farthest_first_by, seeded_centres_by, state_total, UNASSIGNED};
use crate::learners::PlanningTables;
use crate::model::{CountTable, Moments};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// The batch EM sweeps a fresh fit runs at most (it stops earlier once the log-likelihood
/// gains less than `1e-6`).
const SWEEPS: usize = 100;

impl ScRmax {
    /// Resizes the model to `n_types` types, every law uniform (the prior's for the Gaussian
    /// ones), `pi` uniform and every membership `pi`. The held identifications start afresh,
    /// since the labels no longer mean what they meant.
    fn resize(&mut self, n_types: usize) {
        assert!(n_types > 0, "a fit needs at least one type");
        let spec = *self.counts.spec();
        let (nf, na, h) = (self.sites.n_frames(), spec.n_actions, spec.n_outcomes);
        self.cfg.n_types = n_types;
        self.theta = vec![1.0 / h as f64; n_types * nf * na * h];
        if let OutcomeLikelihood::Gaussian(prior) = &self.cfg.likelihood {
            self.gauss = vec![prior.map_law(&Moments::default()); n_types * nf * na];
        }
        self.pi = vec![1.0 / n_types as f64; n_types];
        self.effective = vec![0.0; n_types * nf * na];
        self.lambda = self.pi.repeat(self.sites.n_sites());
        self.tables = PlanningTables::new(spec);
    }

    /// Refits the model at `n_types` types from a hard partition of the sites:
    /// `partition[g]` is site `g`'s type (below `n_types`), or
    /// [`crate::clustering::UNASSIGNED`] for a site without data. The memberships start
    /// one-hot (`pi` for an unassigned site), an undamped M-step turns them into `Theta` and
    /// `pi`, and batch EM runs from there. The labels are the partition's. Returns the
    /// sweeps spent. This is how the CRP learner ([`crate::learners::ScRmaxAuto`]) hands
    /// SC-Rmax a new `K`.
    pub fn refit_from_partition(&mut self, partition: &[u32], n_types: usize) -> usize {
        self.resize(n_types);
        for (row, &z) in self.lambda.chunks_mut(n_types).zip(partition) {
            if z != UNASSIGNED && (z as usize) < n_types {
                row.fill(0.0);
                row[z as usize] = 1.0;
            }
        }
        self.m_step(1.0);
        self.fit(1.0, SWEEPS, 1e-6)
    }

    /// A fresh fit of the same counts at `n_types` types, as a restart makes one (below),
    /// with the sweeps it spent; `None` with fewer than `n_types` visited sites. The CRP
    /// learner proposes one more type this way.
    pub fn fresh_fit_at(&self, n_types: usize) -> (Option<ScRmax>, usize) {
        let mut base = self.clone();
        base.resize(n_types);
        base.fresh_fit()
    }

    /// Fits a fresh model by batch EM from farthest-first types
    /// ([`crate::clustering::farthest_first_by`] over the sites) and
    /// adopts it if it explains the counts better than the current one. Returns the sweeps spent.
    /// With `restart_tries > 1` it also fits that many less one k-means++ seedings, drawn
    /// from a stream of `(seed, updates)`, and adopts the best of all.
    pub fn restart(&mut self) -> usize {
        let (Some(mut fresh), used) = self.fresh_fit() else {
            return 0;
        };
        self.e_step();
        if fresh.log_likelihood > self.log_likelihood + 1e-6 {
            fresh.relabel_like(&self.theta);
            *self = fresh;
        }
        used
    }

    /// The best of `restart_tries` fresh batch fits at the current `K` (see
    /// [`Self::restart`]), and the sweeps spent.
    fn fresh_fit(&self) -> (Option<ScRmax>, usize) {
        let Ok(folded) = self.counts.fold_sites(&self.sites) else {
            return (None, 0);
        };
        let Some((candidates, first)) = self.farthest_first(&folded) else {
            return (None, 0);
        };
        let mut rng =
            ChaCha8Rng::seed_from_u64(self.cfg.seed ^ (self.updates as u64).rotate_left(32));
        let mut used = 1;
        let mut best: Option<ScRmax> = None;
        for attempt in 0..self.cfg.restart_tries {
            let centres = if attempt == 0 {
                first.clone()
            } else {
                match seeded_centres_by(
                    &candidates,
                    self.cfg.n_types,
                    |g, h| self.site_distance(&folded, g, h),
                    &mut rng,
                ) {
                    Some(c) => c,
                    None => break,
                }
            };
            let mut fresh = self.clone();
            fresh.seed_laws(&folded, &centres);
            fresh.pi.fill(1.0 / self.cfg.n_types as f64);
            used += fresh.fit(1.0, SWEEPS, 1e-6);
            if best
                .as_ref()
                .is_none_or(|b| fresh.log_likelihood > b.log_likelihood)
            {
                best = Some(fresh);
            }
        }
        (best, used)
    }

    /// Renames the types so that each keeps, as far as it can, the label of the old type
    /// whose laws it is closest to (greedy matching on the L1 distance of `theta_k..`). The
    /// model is unchanged; labels stay put across a restart, so a state's identification
    /// ([`crate::learners::ExplorationRule::identify`]) and the reported types survive it.
    fn relabel_like(&mut self, old_theta: &[f64]) {
        let old_gauss = self.gauss.clone();
        let kk = self.cfg.n_types;
        let block = self.theta.len() / kk;
        let distance = |new: usize, old: usize| -> f64 {
            let (a, b) = (&self.theta[new * block..], &old_theta[old * block..]);
            a[..block]
                .iter()
                .zip(&b[..block])
                .map(|(x, y)| (x - y).abs())
                .sum()
        };
        let mut pairs: Vec<(f64, usize, usize)> = (0..kk)
            .flat_map(|n| (0..kk).map(move |o| (n, o)))
            .map(|(n, o)| (distance(n, o), n, o))
            .collect();
        pairs.sort_by(|x, y| x.0.total_cmp(&y.0));
        let mut label = vec![usize::MAX; kk];
        let mut taken = vec![false; kk];
        for (_, n, o) in pairs {
            if label[n] == usize::MAX && !taken[o] {
                label[n] = o;
                taken[o] = true;
            }
        }
        let permute = |v: &[f64], width: usize| -> Vec<f64> {
            let mut out = vec![0.0; v.len()];
            for (n, &o) in label.iter().enumerate() {
                out[o * width..(o + 1) * width].copy_from_slice(&v[n * width..(n + 1) * width]);
            }
            out
        };
        self.theta = permute(&self.theta, block);
        if !old_gauss.is_empty() {
            let width = old_gauss.len() / kk;
            for (n, &o) in label.iter().enumerate() {
                self.gauss[o * width..(o + 1) * width]
                    .copy_from_slice(&old_gauss[n * width..(n + 1) * width]);
            }
        }
        self.pi = permute(&self.pi, 1);
        self.effective = permute(&self.effective, self.effective.len() / kk);
        for row in self.lambda.chunks_mut(kk) {
            let old: Vec<f64> = row.to_vec();
            for (n, &o) in label.iter().enumerate() {
                row[o] = old[n];
            }
        }
    }

    /// Farthest-first initial centres among the sites with at least `restart_min_samples`
    /// samples, or every visited site when fewer than `K` have that many
    /// ([`ScRmax::site_distance`] on `folded`, the counts folded per site), with the
    /// candidates. `None` with fewer than `K` visited sites.
    fn farthest_first(&self, folded: &CountTable) -> Option<(Vec<usize>, Vec<usize>)> {
        let total = |g: usize| state_total(folded, g);
        let visited: Vec<usize> = (0..self.sites.n_sites())
            .filter(|&g| total(g) > 0.0)
            .collect();
        let seasoned: Vec<usize> = visited
            .iter()
            .copied()
            .filter(|&g| total(g) >= self.cfg.restart_min_samples)
            .collect();
        let k = self.cfg.n_types;
        let candidates = if seasoned.len() >= k {
            &seasoned
        } else {
            &visited
        };
        let centres = farthest_first_by(candidates, k, total, |g, h| {
            self.site_distance(folded, g, h)
        })?;
        Some((candidates.clone(), centres))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::envs::{Environment, GridConfig, GridWorld, PlantedModel};
    use crate::learners::{Learner, ScRmaxConfig};

    /// The grid with `true_types` types planted in blocks of 16 states, 40 samples a state,
    /// and SC-Rmax at `n_types` types given them.
    fn planted(true_types: usize, n_types: usize) -> (PlantedModel, ScRmax) {
        let grid = GridWorld::new(GridConfig::default()).unwrap();
        let planted = PlantedModel::plant(grid.spec().clone(), true_types, 16, 1);
        let mut sc = ScRmax::new(&planted.env, ScRmaxConfig::new(n_types, 46.0, 3)).unwrap();
        sc.replace_counts(planted.sample_counts(40, 2).unwrap())
            .unwrap();
        (planted, sc)
    }

    #[test]
    fn a_refit_from_a_partition_takes_its_k_and_its_labels() {
        let (planted, mut sc) = planted(4, 2);
        sc.update();
        // The true partition, its labels shifted by one, and one state left without a type.
        let mut partition: Vec<u32> = planted.types.iter().map(|&z| (z + 1) % 4).collect();
        partition[0] = crate::clustering::UNASSIGNED;
        assert!(sc.refit_from_partition(&partition, 4) > 0);
        sc.update();
        assert_eq!(sc.n_types(), 4);
        let types = sc.types();
        let agree = (1..partition.len())
            .filter(|&s| types[s] == partition[s])
            .count();
        assert!(
            agree as f64 > 0.95 * (partition.len() - 1) as f64,
            "{agree}"
        );
        let mut p = vec![0.0; 5];
        for s in 0..partition.len() {
            for a in 0..4 {
                sc.outcome_probs(s, a, &mut p);
                assert!((p.iter().sum::<f64>() - 1.0).abs() < 1e-9);
            }
        }
    }

    #[test]
    fn renaming_after_a_restart_gives_each_type_back_its_label() {
        let (_, mut sc) = planted(3, 3);
        sc.fit(1.0, 500, 1e-9);
        let (types, theta, ll) = (sc.types(), sc.theta.clone(), sc.log_likelihood());
        // The same model under other names: types 0 -> 1 -> 2 -> 0.
        let mut renamed = sc.clone();
        let block = theta.len() / 3;
        for k in 0..3 {
            let to = (k + 1) % 3;
            renamed.theta[to * block..(to + 1) * block]
                .copy_from_slice(&theta[k * block..(k + 1) * block]);
            renamed.pi[to] = sc.pi[k];
            for (row, old) in renamed.lambda.chunks_mut(3).zip(sc.lambda.chunks(3)) {
                row[to] = old[k];
            }
        }
        assert_ne!(renamed.types(), types);
        renamed.relabel_like(&theta);
        assert_eq!(renamed.types(), types);
        assert_eq!(renamed.theta, theta);
        renamed.e_step();
        assert!((renamed.log_likelihood() - ll).abs() < 1e-6 * ll.abs());
    }
}
