//! SC-Rmax's EM restarts: a fresh batch fit from farthest-first types, adopted when it
//! explains the counts better, with the types renamed to keep their labels.

use super::ScRmax;
use crate::clustering::{farthest_first_by, seeded_centres_by, state_total};
use crate::model::CountTable;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

impl ScRmax {
    /// Fits a fresh model by batch EM from farthest-first types
    /// ([`crate::clustering::farthest_first_by`] over the sites) and
    /// adopts it if it explains the counts better than the current one. Returns the sweeps spent.
    /// With `restart_tries > 1` it also fits that many less one k-means++ seedings, drawn
    /// from a stream of `(seed, updates)`, and adopts the best of all.
    pub fn restart(&mut self) -> usize {
        const SWEEPS: usize = 100;
        let Ok(folded) = self.counts.fold_sites(&self.sites) else {
            return 0;
        };
        let Some((candidates, first)) = self.farthest_first(&folded) else {
            return 0;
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
        self.e_step();
        if let Some(mut fresh) = best {
            if fresh.log_likelihood > self.log_likelihood + 1e-6 {
                fresh.relabel_like(&self.theta);
                *self = fresh;
            }
        }
        used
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

    #[test]
    fn renaming_after_a_restart_gives_each_type_back_its_label() {
        let grid = GridWorld::new(GridConfig::default()).unwrap();
        let planted = PlantedModel::plant(grid.spec().clone(), 3, 16, 1);
        let mut sc = ScRmax::new(&planted.env, ScRmaxConfig::new(3, 46.0, 3)).unwrap();
        sc.replace_counts(planted.sample_counts(40, 2).unwrap())
            .unwrap();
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
