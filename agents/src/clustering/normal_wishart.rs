//! The Normal-Inverse-Wishart prior: the conjugate prior of a Gaussian relocation law
//! `N(x | mu, Sigma)` (paper, Eq. 2), and what it gives a type's weighted moments `(W, S, O)`
//! ([`crate::model::Moments`]).
//!
//! Prior `Sigma ~ IW(Psi_0, nu_0)`, `mu | Sigma ~ N(mu_0, Sigma / kappa_0)`. The posterior
//! after moments with mean `xbar = S / W` and scatter `C = O - S S^T / W` (Eq. NIW):
//!
//! ```text
//! kappa_n = kappa_0 + W,   nu_n = nu_0 + W,   mu_n = (kappa_0 mu_0 + S) / kappa_n,
//! Psi_n   = Psi_0 + C + (kappa_0 W / kappa_n) (xbar - mu_0)(xbar - mu_0)^T
//! ```
//!
//! and the marginal likelihood of the data with `mu, Sigma` integrated out:
//!
//! ```text
//! ln p(D) = -W d/2 ln pi + ln G_d(nu_n / 2) - ln G_d(nu_0 / 2)
//!           + nu_0/2 ln |Psi_0| - nu_n/2 ln |Psi_n| + d/2 (ln kappa_0 - ln kappa_n)
//! ```
//!
//! with `G_d` the multivariate Gamma function. Weights may be real (merged sources).

use crate::clustering::ln_gamma;
use crate::model::{Moments, RELOCATION_DIM};
use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

/// The prior's parameters. `Psi_0 = nu_0 diag(scale^2)`, so `scale` is the prior guess of
/// each component's standard deviation, in the relocation's units (m, m, rad).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct NormalWishart {
    /// `mu_0`.
    pub mean: [f64; 3],
    /// `kappa_0 > 0`: pseudo-samples behind `mu_0`.
    pub kappa: f64,
    /// `nu_0 > d - 1`: pseudo-samples behind `Psi_0`.
    pub dof: f64,
    /// Prior standard deviation per component (`Psi_0 = nu_0 diag(scale^2)`).
    pub scale: [f64; 3],
}

/// A Gaussian law `N(mu, Sigma)` with `Sigma^-1` and `ln |Sigma|` kept for scoring.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GaussianLaw {
    /// `mu`.
    pub mean: Vector3<f64>,
    /// `Sigma`.
    pub cov: Matrix3<f64>,
    /// `Sigma^-1`.
    precision: Matrix3<f64>,
    /// `ln |Sigma|`.
    ln_det: f64,
}

impl GaussianLaw {
    /// The law `N(mean, cov)`; `None` unless `cov` is symmetric positive definite.
    pub fn new(mean: Vector3<f64>, cov: Matrix3<f64>) -> Option<Self> {
        let chol = cov.cholesky()?;
        let ln_det = 2.0 * chol.l().diagonal().iter().map(|v| v.ln()).sum::<f64>();
        Some(GaussianLaw {
            mean,
            cov,
            precision: chol.inverse(),
            ln_det,
        })
    }

    /// `sum_i w_i ln N(x_i | mu, Sigma)` from the moments of the `x_i`
    /// (`-W/2 (d ln 2 pi + ln |Sigma|) - 1/2 tr(Sigma^-1 M)`, [`crate::model::Moments`]).
    pub fn ln_likelihood(&self, m: &Moments) -> f64 {
        if m.weight <= 0.0 {
            return 0.0;
        }
        let d = RELOCATION_DIM as f64;
        let scatter = m.scatter_about(&self.mean);
        let quad = self.precision.component_mul(&scatter).sum();
        -0.5 * m.weight * (d * std::f64::consts::TAU.ln() + self.ln_det) - 0.5 * quad
    }

    /// `(1 - eta) self + eta other` on the mean and the covariance (a convex blend of two
    /// positive definite matrices stays positive definite).
    pub fn blend(&self, other: &GaussianLaw, eta: f64) -> GaussianLaw {
        let mean = self.mean * (1.0 - eta) + other.mean * eta;
        let cov = self.cov * (1.0 - eta) + other.cov * eta;
        GaussianLaw::new(mean, cov).unwrap_or(*other)
    }
}

impl NormalWishart {
    /// Checks `kappa_0 > 0`, `nu_0 > d - 1` and finite positive scales.
    pub fn validate(&self) -> Result<(), String> {
        let ok = self.kappa > 0.0
            && self.dof > RELOCATION_DIM as f64 - 1.0
            && self.mean.iter().all(|v| v.is_finite())
            && self.scale.iter().all(|v| v.is_finite() && *v > 0.0)
            && self.kappa.is_finite()
            && self.dof.is_finite();
        if ok {
            Ok(())
        } else {
            Err(format!(
                "a Normal-Inverse-Wishart prior needs kappa > 0, nu > {}, finite mean and positive scales (got {self:?})",
                RELOCATION_DIM - 1
            ))
        }
    }

    fn psi0(&self) -> Matrix3<f64> {
        Matrix3::from_diagonal(&Vector3::from(self.scale.map(|s| self.dof * s * s)))
    }

    /// `(kappa_n, nu_n, mu_n, Psi_n)` of Eq. NIW.
    pub fn posterior(&self, m: &Moments) -> (f64, f64, Vector3<f64>, Matrix3<f64>) {
        let mu0 = Vector3::from(self.mean);
        let kn = self.kappa + m.weight;
        let nn = self.dof + m.weight;
        let mun = (mu0 * self.kappa + m.sum_vector()) / kn;
        let mut psi = self.psi0() + m.scatter();
        if let Some(xbar) = m.mean() {
            let dev = xbar - mu0;
            psi += dev * dev.transpose() * (self.kappa * m.weight / kn);
        }
        (kn, nn, mun, psi)
    }

    /// The posterior's joint mode `mu = mu_n`, `Sigma = Psi_n / (nu_n + d + 2)`: the damped
    /// M-step's law of a type (the prior keeps it proper for a type with little data).
    pub fn map_law(&self, m: &Moments) -> GaussianLaw {
        let (_, nn, mun, psi) = self.posterior(m);
        let cov = psi / (nn + RELOCATION_DIM as f64 + 2.0);
        GaussianLaw::new(mun, cov).expect("Psi_0 is positive definite, so is Psi_n")
    }

    /// `ln p(D)` of Eq. NIW: the data's likelihood under a type never seen before.
    pub fn ln_marginal(&self, m: &Moments) -> f64 {
        if m.weight <= 0.0 {
            return 0.0;
        }
        let d = RELOCATION_DIM as f64;
        let (kn, nn, _, psi) = self.posterior(m);
        let ln_det = |a: Matrix3<f64>| a.determinant().ln();
        -m.weight * d / 2.0 * std::f64::consts::PI.ln() + ln_multi_gamma(nn / 2.0)
            - ln_multi_gamma(self.dof / 2.0)
            + self.dof / 2.0 * ln_det(self.psi0())
            - nn / 2.0 * ln_det(psi)
            + d / 2.0 * (self.kappa.ln() - kn.ln())
    }
}

/// `ln G_d(a) = d(d-1)/4 ln pi + sum_{j=1..d} ln G(a + (1 - j)/2)`, `d = 3`.
fn ln_multi_gamma(a: f64) -> f64 {
    let d = RELOCATION_DIM as f64;
    d * (d - 1.0) / 4.0 * std::f64::consts::PI.ln()
        + (1..=RELOCATION_DIM)
            .map(|j| ln_gamma(a + (1.0 - j as f64) / 2.0))
            .sum::<f64>()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn prior() -> NormalWishart {
        NormalWishart {
            mean: [0.0; 3],
            kappa: 0.1,
            dof: 5.0,
            scale: [0.05, 0.05, 0.1],
        }
    }

    /// ln of the multivariate Student-t density `t_nu(x | mu, Sigma)`, `d = 3`.
    fn ln_student(x: Vector3<f64>, nu: f64, mu: Vector3<f64>, sigma: Matrix3<f64>) -> f64 {
        let d = 3.0;
        let dev = x - mu;
        let q = (dev.transpose() * sigma.try_inverse().unwrap() * dev)[0];
        ln_gamma((nu + d) / 2.0)
            - ln_gamma(nu / 2.0)
            - d / 2.0 * (nu * std::f64::consts::PI).ln()
            - 0.5 * sigma.determinant().ln()
            - (nu + d) / 2.0 * (1.0 + q / nu).ln()
    }

    #[test]
    fn the_marginal_is_the_product_of_the_sequential_predictives() {
        // Chain rule: ln p(x_1..x_n) = sum_i ln p(x_i | x_<i), each a Student-t with
        // nu_n - d + 1 degrees of freedom, centre mu_n and scale Psi_n (kappa_n + 1) / (kappa_n (nu_n - d + 1)).
        let xs = [
            [0.12, -0.01, 0.05],
            [0.09, 0.02, -0.03],
            [0.15, 0.00, 0.10],
            [0.11, -0.03, 0.02],
            [0.08, 0.01, -0.06],
        ];
        let p = prior();
        let mut m = Moments::default();
        let mut chain = 0.0;
        for x in xs {
            let (kn, nn, mun, psi) = p.posterior(&m);
            let nu = nn - 3.0 + 1.0;
            chain += ln_student(Vector3::from(x), nu, mun, psi * ((kn + 1.0) / (kn * nu)));
            m.add(x, 1.0);
        }
        let direct = p.ln_marginal(&m);
        assert!((direct - chain).abs() < 1e-9, "{direct} vs {chain}");
    }

    #[test]
    fn moments_likelihood_matches_the_sum_of_densities() {
        let law = GaussianLaw::new(
            Vector3::new(0.1, 0.0, 0.02),
            Matrix3::new(4e-3, 1e-3, 0.0, 1e-3, 2e-3, 5e-4, 0.0, 5e-4, 9e-3),
        )
        .unwrap();
        let xs = [[0.12, -0.01, 0.05], [0.0, 0.05, -0.1], [0.2, 0.0, 0.0]];
        let mut m = Moments::default();
        let mut direct = 0.0;
        for x in xs {
            m.add(x, 1.5);
            let dev = Vector3::from(x) - law.mean;
            let q = (dev.transpose() * law.cov.try_inverse().unwrap() * dev)[0];
            direct += 1.5
                * (-0.5 * (3.0 * std::f64::consts::TAU.ln() + law.cov.determinant().ln())
                    - 0.5 * q);
        }
        assert!((law.ln_likelihood(&m) - direct).abs() < 1e-9);
    }

    #[test]
    fn the_map_law_tends_to_the_sample_law_and_stays_proper_without_data() {
        let p = prior();
        let empty = p.map_law(&Moments::default());
        assert!(empty.cov.determinant() > 0.0);
        let mut m = Moments::default();
        let mut x = 0.0f64;
        for i in 0..20_000 {
            x = (x * 7.3 + 0.37).fract();
            m.add(
                [
                    0.1 + 0.02 * (x - 0.5),
                    0.01 * ((i % 3) as f64 - 1.0),
                    0.05 * (x - 0.5),
                ],
                1.0,
            );
        }
        let law = p.map_law(&m);
        assert!((law.mean - m.mean().unwrap()).norm() < 1e-3);
        let sample = m.scatter() / m.weight;
        assert!((law.cov - sample).norm() < 0.05 * sample.norm() + 1e-5);
    }
}
