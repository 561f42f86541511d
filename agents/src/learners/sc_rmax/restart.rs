//! SC-Rmax's EM restarts: a fresh batch fit from farthest-first types, adopted when it
//! explains the counts better, with the types renamed to keep their labels.

use super::ScRmax;
use crate::clustering::{farthest_first, smoothed_law, state_total};

impl ScRmax {
    /// Fits a fresh model by batch EM from farthest-first types
    /// ([`crate::clustering::farthest_first`]) and
    /// adopts it if it explains the counts better than the current one. Returns the sweeps spent.
    pub fn restart(&mut self) -> usize {
        const SWEEPS: usize = 100;
        let Some(theta) = self.farthest_first() else {
            return 0;
        };
        let mut fresh = self.clone();
        fresh.theta = theta;
        fresh.pi.fill(1.0 / self.cfg.n_types as f64);
        let used = fresh.fit(1.0, SWEEPS, 1e-6);
        self.e_step();
        if fresh.log_likelihood > self.log_likelihood + 1e-6 {
            fresh.relabel_like(&self.theta);
            *self = fresh;
        }
        used + 1
    }

    /// Renames the types so that each keeps, as far as it can, the label of the old type
    /// whose laws it is closest to (greedy matching on the L1 distance of `theta_k..`). The
    /// model is unchanged; labels stay put across a restart, so a state's identification
    /// ([`crate::learners::ExplorationRule::identify`]) and the reported types survive it.
    fn relabel_like(&mut self, old_theta: &[f64]) {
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
        self.pi = permute(&self.pi, 1);
        self.effective = permute(&self.effective, self.effective.len() / kk);
        for row in self.lambda.chunks_mut(kk) {
            let old: Vec<f64> = row.to_vec();
            for (n, &o) in label.iter().enumerate() {
                row[o] = old[n];
            }
        }
    }

    /// Farthest-first initial types ([`crate::clustering::farthest_first`] over the states
    /// with at least `restart_min_samples` samples, or every visited state when fewer than
    /// `K` have that many): each centre's smoothed outcome laws. `None` with fewer than `K`
    /// visited states.
    fn farthest_first(&self) -> Option<Vec<f64>> {
        let spec = *self.counts.spec();
        let (na, h) = (spec.n_actions, spec.n_outcomes);
        let alpha = self.cfg.alpha0;
        let visited: Vec<usize> = (0..spec.n_states)
            .filter(|&s| state_total(&self.counts, s) > 0.0)
            .collect();
        let seasoned: Vec<usize> = visited
            .iter()
            .copied()
            .filter(|&s| state_total(&self.counts, s) >= self.cfg.restart_min_samples)
            .collect();
        let k = self.cfg.n_types;
        let candidates = if seasoned.len() >= k {
            &seasoned
        } else {
            &visited
        };
        let centres = farthest_first(&self.counts, candidates, k, alpha)?;
        // Each centre's laws; actions it has no data for take the pooled law of all states.
        let pooled: Vec<Vec<f64>> = (0..na)
            .map(|a| {
                let mut row = vec![alpha; h];
                for &s in &visited {
                    for (r, c) in row.iter_mut().zip(self.counts.row(s, a)) {
                        *r += c;
                    }
                }
                let z: f64 = row.iter().sum();
                row.into_iter().map(|r| r / z).collect()
            })
            .collect();
        let mut theta = Vec::with_capacity(self.theta.len());
        for &c in &centres {
            for (a, pooled_a) in pooled.iter().enumerate() {
                theta.extend(if self.counts.visits(c, a) > 0.0 {
                    smoothed_law(&self.counts, c, a, alpha)
                } else {
                    pooled_a.clone()
                });
            }
        }
        Some(theta)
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
