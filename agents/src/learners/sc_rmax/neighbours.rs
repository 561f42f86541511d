//! The planning law's neighbour coupling (Eq. S): terrain types form contiguous regions, so
//! the law a site is planned (and measured) with reads its neighbours' memberships as well as
//! its own data.
//!
//! ```text
//! lambda~_g^(0)  = lambda_g
//! lambda~_gk^(i+1)  ∝  lambda_gk exp(beta sum_{h ~ g} lambda~_hk^(i))        (Eq. S)
//! P(o | s, a) = sum_k lambda~_{g(s) k} theta_{k f(s) a o}
//! ```
//!
//! `h ~ g` when an outcome of one of `g`'s states leads to a state of `h` (read from `eta`),
//! and the sweeps are the mean-field updates of a Potts prior `exp(beta [x_g = x_h])` over
//! neighbouring sites. Only the planning law reads `lambda~`. The E-step, the M-step and every
//! piece of a site's [`crate::learners::TypeEvidence`] read the site's own `lambda`, so a site
//! whose neighbours vote for a type stays unidentified, and keeps its bonus, until its own data
//! agree (`docs/exploration_log.md`: the same prior inside the E-step stopped the sampling and
//! made model precision worse).

use crate::model::{EnvSpec, Sites};

/// The sites each site's outcomes lead to, other than itself (`h ~ g` of Eq. S), sorted.
pub(super) fn site_neighbours(env: &EnvSpec, sites: &Sites) -> Vec<Vec<u32>> {
    let spec = env.ram.spec();
    let mut neighbours = vec![Vec::new(); sites.n_sites()];
    for s in 0..spec.n_states {
        let g = sites.site(s);
        for o in 0..spec.n_outcomes {
            let h = sites.site(env.ram.eta_unchecked(s, o));
            if h != g {
                neighbours[g].push(h as u32);
            }
        }
    }
    for n in &mut neighbours {
        n.sort_unstable();
        n.dedup();
    }
    neighbours
}

/// `lambda~` of Eq. S after `sweeps` synchronous mean-field sweeps at coupling `beta`, from the
/// memberships `lambda` (`G x K`, rows summing to 1); a site without an entry in
/// `neighbours` has none. `beta = 0` or no sweep returns `lambda`.
pub(super) fn coupled_membership(
    lambda: &[f64],
    neighbours: &[Vec<u32>],
    n_types: usize,
    beta: f64,
    sweeps: usize,
) -> Vec<f64> {
    let kk = n_types;
    let mut current = lambda.to_vec();
    if beta == 0.0 || sweeps == 0 {
        return current;
    }
    let mut next = vec![0.0; lambda.len()];
    let mut field = vec![0.0; kk];
    for _ in 0..sweeps {
        for g in 0..lambda.len() / kk {
            let around = neighbours.get(g).map_or(&[][..], Vec::as_slice);
            field.fill(0.0);
            for &h in around {
                let h = h as usize;
                for (f, l) in field.iter_mut().zip(&current[h * kk..(h + 1) * kk]) {
                    *f += l;
                }
            }
            // Shifted by the largest field, so the exponentials cannot overflow.
            let top = field.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
            let own = &lambda[g * kk..(g + 1) * kk];
            let row = &mut next[g * kk..(g + 1) * kk];
            let mut z = 0.0;
            for ((r, &l), &f) in row.iter_mut().zip(own).zip(&field) {
                *r = l * (beta * (f - top)).exp();
                z += *r;
            }
            if z > 0.0 {
                row.iter_mut().for_each(|r| *r /= z);
            } else {
                row.copy_from_slice(own);
            }
        }
        std::mem::swap(&mut current, &mut next);
    }
    current
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::envs::{Environment, GridConfig, GridWorld};
    use crate::experiment::mean_l1_error;
    use crate::learners::{Learner, ScRmax, ScRmaxConfig};

    /// The paper's grid with every other open state (a checkerboard) given `samples` draws
    /// of each action from the true law, and the rest unvisited; SC-Rmax fitted to them at
    /// coupling `beta`. Returns the mean L1 error of the law it plans with over the grid's
    /// open states, the unvisited ones included.
    fn checkerboard_error(beta: f64, samples: usize) -> f64 {
        let mut env = GridWorld::new(GridConfig::default()).unwrap();
        let cfg = ScRmaxConfig {
            neighbour_coupling: beta,
            ..ScRmaxConfig::new(3, 46.0, 0)
        };
        let mut sc = ScRmax::new(env.spec(), cfg).unwrap();
        let states = env.eval_states();
        let width = env.config().width;
        for &s in states
            .iter()
            .filter(|&&s| (s % width + s / width).is_multiple_of(2))
        {
            for a in 0..4 {
                for _ in 0..samples {
                    sc.observe(&env.sample_at(s, a), 1.0).unwrap();
                }
            }
        }
        sc.fit(1.0, 500, 1e-9);
        sc.update();
        mean_l1_error(&sc, &env.spec().ram, env.true_probs(), &states)
    }

    #[test]
    fn the_coupling_lets_unvisited_states_take_their_regions_law() {
        // Without the coupling an unvisited state's law is the prior's mixture of the three
        // laws, with it mostly the law of its region.
        let (own, coupled) = (checkerboard_error(0.0, 3), checkerboard_error(1.0, 3));
        assert!(coupled < 0.6 * own, "coupled {coupled:.3}, own {own:.3}");
    }

    /// The 3 x 3 grid's 4-neighbourhoods, site `3 y + x`.
    fn three_by_three() -> Vec<Vec<u32>> {
        (0..9)
            .map(|g: i32| {
                let (x, y) = (g % 3, g / 3);
                [(0, 1), (1, 0), (0, -1), (-1, 0)]
                    .iter()
                    .map(|(dx, dy)| (x + dx, y + dy))
                    .filter(|&(x, y)| (0..3).contains(&x) && (0..3).contains(&y))
                    .map(|(x, y)| (3 * y + x) as u32)
                    .collect()
            })
            .collect()
    }

    /// Two-type memberships of the 3 x 3 grid: every site at `around`, the centre (site 4,
    /// entries 8 and 9) at `centre`.
    fn centre_among(around: [f64; 2], centre: [f64; 2]) -> Vec<f64> {
        let mut lambda: Vec<f64> = (0..9).flat_map(|_| around).collect();
        lambda[8..10].copy_from_slice(&centre);
        lambda
    }

    #[test]
    fn a_site_whose_own_data_are_unsure_takes_its_neighbours_type_but_clear_data_win() {
        let neighbours = three_by_three();
        // Eight sites clearly of type 0; the centre's own data mildly favour type 1.
        let mut lambda = centre_among([0.95, 0.05], [0.4, 0.6]);
        let coupled = coupled_membership(&lambda, &neighbours, 2, 1.0, 5);
        assert!(coupled[8] > 0.9, "centre {:?}", &coupled[8..10]);
        // The neighbours' agreement sharpens, never flips, the sites that agree.
        assert!(coupled[0] > lambda[0]);
        // Clear data of type 1 (odds 999) outweigh four neighbours (at most 4 nats).
        lambda[8..10].copy_from_slice(&[0.001, 0.999]);
        let coupled = coupled_membership(&lambda, &neighbours, 2, 1.0, 5);
        assert!(coupled[9] > 0.9, "centre {:?}", &coupled[8..10]);
        // No coupling, or no sweep: the memberships themselves.
        assert_eq!(coupled_membership(&lambda, &neighbours, 2, 0.0, 5), lambda);
        assert_eq!(coupled_membership(&lambda, &neighbours, 2, 1.0, 0), lambda);
    }

    #[test]
    fn an_unvisited_site_between_sites_of_one_type_takes_that_type() {
        let neighbours = three_by_three();
        // The centre has no data: its membership is the prior, even between two types.
        let lambda = centre_among([0.02, 0.98], [0.5, 0.5]);
        let coupled = coupled_membership(&lambda, &neighbours, 2, 1.0, 5);
        assert!(coupled[9] > 0.95, "centre {:?}", &coupled[8..10]);
        for row in coupled.chunks(2) {
            assert!((row.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        }
    }
}
