//! How real data corrects what simulation taught: once a state-action has real samples, its
//! sim counts become a prior of bounded strength, and real evidence outweighs it as it arrives.
//!
//! For every state-action `(s, a)` with `N_sim = sum_o n_sim[s][a][o]` sim samples and
//! `N_real` real ones, the counts handed to the agent are
//!
//! ```text
//! n[s][a][o] = n_sim[s][a][o]                                   if N_real = 0
//!            = min(1, c / N_sim) * n_sim[s][a][o] + w * n_real[s][a][o]   otherwise
//! ```
//!
//! i.e. the posterior of a Dirichlet prior centred on the sim's outcome frequencies with at
//! most `c` pseudo-counts (`prior_strength`), updated by the real counts weighted `w`
//! (`real_weight`). The sim's share of the estimate, `c / (c + w N_real)`, falls as real
//! samples of `(s, a)` come in, so however many sim samples there are, `c / w` real samples
//! carry as much weight as all of them. A pair the robot has not tried keeps all its sim
//! evidence: there is nothing to correct it with, and capping it would only throw away
//! precision the simulation paid for. With `c = infinity` this is plain pooling
//! `n_sim + w n_real`. The displacement moments of `(s, a)` take the same scale and weight, so
//! a type's continuous law is corrected by real data exactly as its outcome law is.

use crate::model::{CountTable, RamError};

/// The sim-prior rule above.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimToReal {
    /// `c`: the most pseudo-counts the sim contributes to one state-action.
    pub prior_strength: f64,
    /// `w`: the weight of one real sample.
    pub real_weight: f64,
}

impl SimToReal {
    /// The planning counts from the sim and real tables (same sizes).
    pub fn merge(&self, sim: &CountTable, real: &CountTable) -> Result<CountTable, RamError> {
        crate::model::check_weight(self.real_weight)?;
        // `c = inf` is allowed (plain pooling); NaN and `c <= 0` are not.
        if self.prior_strength.is_nan() {
            return Err(RamError::NotFinite {
                what: "sim prior strength",
                value: self.prior_strength,
            });
        }
        if self.prior_strength <= 0.0 {
            return Err(RamError::NegativeWeight(self.prior_strength));
        }
        sim.spec().check_same(real.spec())?;
        let h = sim.spec().n_outcomes;
        let mut n = Vec::with_capacity(sim.as_slice().len());
        let mut scales = Vec::with_capacity(sim.as_slice().len() / h);
        for (srow, rrow) in sim.as_slice().chunks(h).zip(real.as_slice().chunks(h)) {
            let n_sim: f64 = srow.iter().sum();
            let has_real = rrow.iter().any(|&r| r > 0.0);
            let scale = if has_real && n_sim > self.prior_strength {
                self.prior_strength / n_sim
            } else {
                1.0
            };
            scales.push(scale);
            n.extend(
                srow.iter()
                    .zip(rrow)
                    .map(|(s, r)| scale * s + self.real_weight * r),
            );
        }
        let moments = sim
            .moments()
            .merge_scaled(&scales, real.moments(), self.real_weight)?;
        CountTable::from_parts(*sim.spec(), n, moments)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{RamSpec, Transition};

    #[test]
    fn sim_is_capped_and_real_takes_over() {
        let spec = RamSpec::new(1, 1, 2);
        let t = |o| Transition {
            state: 0,
            action: 0,
            outcome: o,
            reward: 0.0,
            displacement: Some(crate::model::Displacement {
                forward_m: if o == 0 { 0.1 } else { 0.3 },
                ..Default::default()
            }),
        };
        let mut sim = CountTable::new(spec);
        for _ in 0..1000 {
            sim.observe(&t(0), 1.0).unwrap();
        }
        let mut real = CountTable::new(spec);
        for _ in 0..30 {
            real.observe(&t(1), 1.0).unwrap();
        }
        let rule = SimToReal {
            prior_strength: 10.0,
            real_weight: 1.0,
        };
        let n = rule.merge(&sim, &real).unwrap();
        assert_eq!(n.row(0, 0), &[10.0, 30.0]);
        // The moments take the same scale: 10 sim samples at 0.1 m, 30 real at 0.3 m.
        let m = n.moments().get(0, 0);
        assert!((m.weight - 40.0).abs() < 1e-9);
        assert!((m.mean().unwrap()[0] - 0.25).abs() < 1e-6);
        // Pooled, the 1000 sim samples would still say outcome 0 with 97 %.
        let pooled = CountTable::merge_weighted(spec, &[(&sim, 1.0), (&real, 1.0)]).unwrap();
        assert!(pooled.get(0, 0, 0) / pooled.visits(0, 0) > 0.97);
        // A pair the robot never tried keeps every sim count.
        let untried = SimToReal {
            prior_strength: 10.0,
            real_weight: 1.0,
        }
        .merge(&sim, &CountTable::new(spec))
        .unwrap();
        assert_eq!(untried.row(0, 0), &[1000.0, 0.0]);
        let plain = SimToReal {
            prior_strength: f64::INFINITY,
            real_weight: 1.0,
        }
        .merge(&sim, &real)
        .unwrap();
        assert_eq!(plain, pooled);
        assert!(SimToReal {
            prior_strength: f64::NAN,
            real_weight: 1.0
        }
        .merge(&sim, &real)
        .is_err());
    }
}
