//! The merge and split moves of the CRP clustering (see the module docs of `crp.rs`): each is
//! kept only when it raises the collapsed posterior `ln p(z | n)`.

use super::crp::CrpClustering;
use super::dirichlet_multinomial::ln_gamma;
use super::farthest_first::{farthest_first, farthest_first_by, relocation_distance, state_total};
use super::pool::{Pool, StateCounts};
use crate::model::CountTable;

impl CrpClustering {
    /// `ln p` of a split of a type into `a` and `b`, minus that of the whole `ab`.
    fn split_gain(&self, a: &Pool, b: &Pool, ab: &Pool) -> f64 {
        let h = self.spec.n_outcomes;
        self.cfg.concentration.ln() + ln_gamma(a.size as f64) + ln_gamma(b.size as f64)
            - ln_gamma(ab.size as f64)
            + a.ln_marginal(h, &self.cfg)
            + b.ln_marginal(h, &self.cfg)
            - ab.ln_marginal(h, &self.cfg)
    }

    /// Merges, best pair first, every two types whose merge raises the posterior. Returns
    /// the merges made. `O(K^2 A H)` per merge.
    pub fn merge_pass(&mut self) -> usize {
        let mut merges = 0;
        loop {
            let mut best: Option<(f64, usize, usize)> = None;
            for k in 0..self.pools.len() {
                for l in k + 1..self.pools.len() {
                    let mut ab = self.pools[k].clone();
                    ab.absorb(&self.pools[l]);
                    let gain = -self.split_gain(&self.pools[k], &self.pools[l], &ab);
                    if gain > 0.0 && best.is_none_or(|(g, _, _)| gain > g) {
                        best = Some((gain, k, l));
                    }
                }
            }
            let Some((_, k, l)) = best else {
                return merges;
            };
            let gone = self.pools[l].clone();
            self.pools[k].absorb(&gone);
            self.pools[l].size = 0;
            for z in &mut self.assignment {
                if *z == l as u32 {
                    *z = k as u32;
                }
            }
            self.remove_type(l);
            merges += 1;
        }
    }

    /// Tries the split move of the module docs on every type that existed at the call;
    /// returns the splits kept. The types must be pooled from `counts`.
    pub fn split_pass(&mut self, counts: &CountTable) -> usize {
        let mut splits = 0;
        for k in 0..self.pools.len() {
            if let Some((members, side)) = self.propose_split(counts, k) {
                let new = self.pools.len() as u32;
                let mut half = Pool::empty(&self.spec);
                let h = self.spec.n_outcomes;
                for (&s, &b) in members.iter().zip(&side) {
                    if b {
                        let x = StateCounts::of(counts, s);
                        self.pools[k].add(&x, h, -1.0);
                        half.add(&x, h, 1.0);
                        self.assignment[s] = new;
                    }
                }
                self.pools.push(half);
                splits += 1;
            }
        }
        splits
    }

    /// A split of type `k` with positive gain: its members and, for each, whether it goes to
    /// the new half. The half with the centre of most data keeps the label `k`.
    fn propose_split(&self, counts: &CountTable, k: usize) -> Option<(Vec<usize>, Vec<bool>)> {
        let (h, beta) = (self.spec.n_outcomes, self.cfg.prior_strength);
        let members: Vec<usize> = (0..self.spec.n_states)
            .filter(|&s| self.assignment[s] == k as u32)
            .collect();
        if members.len() < 2 {
            return None;
        }
        // Seeds among the well-sampled members: a state with a sample or two looks far from
        // everything and would seed a split that explains nothing.
        let most = members
            .iter()
            .map(|&s| state_total(counts, s))
            .fold(0.0, f64::max);
        let candidates: Vec<usize> = members
            .iter()
            .copied()
            .filter(|&s| state_total(counts, s) >= 0.5 * most)
            .collect();
        let seeds = match &self.cfg.relocation_prior {
            None => farthest_first(counts, &candidates, 2, beta)?,
            Some(prior) => farthest_first_by(
                &candidates,
                2,
                |s| state_total(counts, s),
                |s, t| relocation_distance(counts, s, t, &prior.scale),
            )?,
        };
        if seeds[0] == seeds[1] {
            return None;
        }
        let data: Vec<StateCounts> = members
            .iter()
            .map(|&s| StateCounts::of(counts, s))
            .collect();
        let mut halves = [Pool::empty(&self.spec), Pool::empty(&self.spec)];
        let mut side = vec![false; members.len()];
        // The two seeds first, one in each half, then the others by data, most first: a
        // seed met late would find the other half already grown over everything.
        let is_seed = |i: usize| members[i] == seeds[0] || members[i] == seeds[1];
        let mut order: Vec<usize> = (0..members.len()).collect();
        order.sort_by(|&i, &j| {
            is_seed(j)
                .cmp(&is_seed(i))
                .then(state_total(counts, members[j]).total_cmp(&state_total(counts, members[i])))
                .then(i.cmp(&j))
        });
        let score = |pool: &Pool, x: &StateCounts| {
            let prior = if pool.size == 0 {
                self.cfg.concentration
            } else {
                pool.size as f64
            };
            prior.ln() + pool.ln_predictive(x, h, &self.cfg)
        };
        for &i in &order {
            let b = if members[i] == seeds[0] {
                false
            } else if members[i] == seeds[1] {
                true
            } else if let Some(prior) = &self.cfg.relocation_prior {
                // Relocations: the nearer seed. A half's predictive broadens as it grows, so
                // scoring one by one would let the first half to grow take everything.
                let d = |seed: usize| relocation_distance(counts, members[i], seed, &prior.scale);
                d(seeds[1]) < d(seeds[0])
            } else {
                score(&halves[1], &data[i]) > score(&halves[0], &data[i])
            };
            side[i] = b;
            halves[b as usize].add(&data[i], h, 1.0);
        }
        for _ in 0..2 {
            for i in 0..members.len() {
                let from = side[i] as usize;
                if halves[from].size == 1 {
                    continue;
                }
                halves[from].add(&data[i], h, -1.0);
                let to = (score(&halves[1], &data[i]) > score(&halves[0], &data[i])) as usize;
                side[i] = to == 1;
                halves[to].add(&data[i], h, 1.0);
            }
        }
        if halves[0].size == 0 || halves[1].size == 0 {
            return None;
        }
        let gain = self.split_gain(&halves[0], &halves[1], &self.pools[k]);
        (gain > 1e-9).then_some((members, side))
    }
}
