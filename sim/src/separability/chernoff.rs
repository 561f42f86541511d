//! Chernoff information between two laws of the same observation, continuous (3-D Gaussian
//! fits of the body-frame relocation) or categorical (the 27-outcome histogram).
//!
//! Every measure here is built on the **Chernoff exponent** of two laws `p` and `q`,
//!
//! ```text
//! k(λ) = −ln ∫ p(x)^λ q(x)^(1−λ) dx,        λ in [0, 1],
//! ```
//!
//! which is concave in `λ` with `k(0) = k(1) = 0`, and the **Chernoff information**
//! `C(p, q) = max_λ k(λ)`: the best exponent of the error of a test between `p` and `q`
//! from `n` independent samples, `P_error ≤ exp(−n C)` (Cover & Thomas, Elements of
//! Information Theory, Thm. 11.9.1). `C` is symmetric: swapping `p` and `q` maps `λ` to
//! `1 − λ`, so the convention (which law carries `λ`) changes the maximiser, never `C`. The maximum is found by golden-section search, valid since `k` is concave.

use nalgebra::{Matrix3, Vector3};

/// Golden-section iterations: the bracket shrinks to `0.618^64 < 1e-13` of `[0, 1]`.
const GOLDEN_ITERATIONS: usize = 64;

/// A Gaussian law of the relocation `(Δforward, Δlateral, Δθ)`: `N(μ, Σ)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gaussian3 {
    /// The mean `μ` (m, m, rad).
    pub mean: Vector3<f64>,
    /// The covariance `Σ` (m², m², rad² on the diagonal).
    pub cov: Matrix3<f64>,
}

impl Gaussian3 {
    /// The maximum-likelihood mean and the unbiased covariance of `points` with `ridge`
    /// added to the diagonal: `μ = Σ_i x_i / n`, `Σ = Σ_i (x_i − μ)(x_i − μ)ᵀ / (n − 1) +
    /// ridge·I` (just `ridge·I` for fewer than two points). The ridge keeps a degenerate fit
    /// (a component that never varies) positive definite, so every measure stays finite.
    pub fn fit(points: &[[f64; 3]], ridge: f64) -> Self {
        let n = points.len();
        let mean = points
            .iter()
            .fold(Vector3::zeros(), |acc, p| acc + Vector3::from(*p))
            / n.max(1) as f64;
        let scatter = points.iter().fold(Matrix3::zeros(), |acc, p| {
            let d = Vector3::from(*p) - mean;
            acc + d * d.transpose()
        });
        let cov = if n >= 2 {
            scatter / (n - 1) as f64
        } else {
            Matrix3::zeros()
        };
        Gaussian3 {
            mean,
            cov: cov + Matrix3::identity() * ridge,
        }
    }

    /// The same law with the off-diagonal covariances dropped: independent components, the
    /// diagonal Gaussian of the paper's Eq. 2–4.
    pub fn diagonal(&self) -> Self {
        Gaussian3 {
            mean: self.mean,
            cov: Matrix3::from_diagonal(&self.cov.diagonal()),
        }
    }
}

/// The Chernoff exponent of two Gaussians (Nielsen, "Chernoff information of exponential
/// families", 2011):
///
/// ```text
/// k(λ) = λ(1−λ)/2 · Δμᵀ Σ_λ⁻¹ Δμ + ½ ln( det Σ_λ / (det Σ_p^(1−λ) · det Σ_q^λ) ),
/// Σ_λ = (1−λ) Σ_p + λ Σ_q,   Δμ = μ_q − μ_p,
/// ```
///
/// which is `−ln ∫ p^λ q^(1−λ)`, the module's convention: the law with exponent `λ` gets the
/// weight `1 − λ` in `Σ_λ` and in the determinants (in 1-D, `∫ p^λ q^(1−λ) =
/// σ_p^(1−λ) σ_q^λ / √((1−λ)σ_p² + λσ_q²)` at equal means; tested against quadrature). At
/// `λ = ½` it is the Bhattacharyya distance. Determinants and the solve come from Cholesky
/// factors; NaN if a covariance is not positive definite.
pub fn gaussian_exponent(p: &Gaussian3, q: &Gaussian3, lambda: f64) -> f64 {
    let sigma = p.cov * (1.0 - lambda) + q.cov * lambda;
    let (Some(c), Some(cp), Some(cq)) = (sigma.cholesky(), p.cov.cholesky(), q.cov.cholesky())
    else {
        return f64::NAN;
    };
    let ln_det = |l: &Matrix3<f64>| 2.0 * l.diagonal().iter().map(|d| d.ln()).sum::<f64>();
    let dmu = q.mean - p.mean;
    let mahalanobis = dmu.dot(&c.solve(&dmu));
    let ln_det_ratio = ln_det(&c.l()) - (1.0 - lambda) * ln_det(&cp.l()) - lambda * ln_det(&cq.l());
    0.5 * lambda * (1.0 - lambda) * mahalanobis + 0.5 * ln_det_ratio
}

/// The Chernoff exponent of two histograms over the same outcomes:
/// `k(λ) = −ln Σ_o p_o^λ q_o^(1−λ)`.
pub fn histogram_exponent(p: &[f64], q: &[f64], lambda: f64) -> f64 {
    -p.iter()
        .zip(q)
        .map(|(&po, &qo)| po.powf(lambda) * qo.powf(1.0 - lambda))
        .sum::<f64>()
        .ln()
}

/// `C = max_λ∈[0,1] k(λ)` for a concave exponent `k` with `k(0) = k(1) = 0`, by
/// golden-section search (never below 0, the value at the ends).
pub fn chernoff_information(exponent: impl Fn(f64) -> f64) -> f64 {
    let ratio = (5f64.sqrt() - 1.0) / 2.0;
    let (mut lo, mut hi) = (0.0, 1.0);
    let mut x1 = hi - ratio * (hi - lo);
    let mut x2 = lo + ratio * (hi - lo);
    let (mut k1, mut k2) = (exponent(x1), exponent(x2));
    for _ in 0..GOLDEN_ITERATIONS {
        if k1 < k2 {
            lo = x1;
            (x1, k1) = (x2, k2);
            x2 = lo + ratio * (hi - lo);
            k2 = exponent(x2);
        } else {
            hi = x2;
            (x2, k2) = (x1, k1);
            x1 = hi - ratio * (hi - lo);
            k1 = exponent(x1);
        }
    }
    k1.max(k2).max(0.0)
}

/// `C(p, q)` of two Gaussians (see [`gaussian_exponent`]).
pub fn gaussian_chernoff(p: &Gaussian3, q: &Gaussian3) -> f64 {
    chernoff_information(|l| gaussian_exponent(p, q, l))
}

/// `C(p, q) = −min_λ ln Σ_o p_o^λ q_o^(1−λ)` of two histograms (see [`histogram_exponent`]).
pub fn histogram_chernoff(p: &[f64], q: &[f64]) -> f64 {
    chernoff_information(|l| histogram_exponent(p, q, l))
}

/// The Chernoff information of one sample with a uniformly random, observed action among
/// `n_actions`, given each action's exponent `k_a(λ)`. The sample is the pair `(a, x)` with
/// law `P(a, x) = p_a(x) / A`, so
///
/// ```text
/// C_random = max_λ −ln( (1/A) Σ_a exp(−k_a(λ)) ),
/// ```
///
/// computed as a log-sum-exp. It is at most the mean of the per-action `C_a` (Jensen, and
/// one `λ` for all actions), and equals it when every action is equally informative.
pub fn random_action_chernoff(n_actions: usize, exponent: impl Fn(usize, f64) -> f64) -> f64 {
    chernoff_information(|l| {
        let neg: Vec<f64> = (0..n_actions).map(|a| -exponent(a, l)).collect();
        let top = neg.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let sum: f64 = neg.iter().map(|v| (v - top).exp()).sum();
        -(top + (sum / n_actions as f64).ln())
    })
}

/// The samples per state that tell two laws apart with error at most `delta`, from the
/// Chernoff bound `P_error ≤ exp(−n C)`: `n = ln(1/δ) / C` (infinite when `C = 0`).
pub fn implied_samples(information: f64, delta: f64) -> f64 {
    (1.0 / delta).ln() / information
}

/// The add-½ (Jeffreys) smoothed histogram of `outcomes` over `n_outcomes` bins:
/// `p_o = (n_o + ½) / (n + n_outcomes / 2)`. No bin is empty, so `C` stays finite.
pub fn smoothed_histogram(
    outcomes: impl IntoIterator<Item = usize>,
    n_outcomes: usize,
) -> Vec<f64> {
    let mut counts = vec![0.5; n_outcomes];
    for o in outcomes {
        counts[o] += 1.0;
    }
    let total: f64 = counts.iter().sum();
    counts.iter().map(|c| c / total).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gaussian(mean: [f64; 3], cov: Matrix3<f64>) -> Gaussian3 {
        Gaussian3 {
            mean: Vector3::from(mean),
            cov,
        }
    }

    fn spd() -> Matrix3<f64> {
        Matrix3::new(0.04, 0.01, 0.0, 0.01, 0.09, -0.02, 0.0, -0.02, 0.25)
    }

    #[test]
    fn equal_covariance_gaussians_give_an_eighth_of_the_mahalanobis_distance() {
        let (p, q) = (
            gaussian([0.1, 0.0, 0.2], spd()),
            gaussian([0.3, -0.1, 0.0], spd()),
        );
        let dmu = q.mean - p.mean;
        let expected = dmu.dot(&(spd().try_inverse().unwrap() * dmu)) / 8.0;
        assert!(expected > 0.1, "{expected}");
        assert!((gaussian_chernoff(&p, &q) - expected).abs() < 1e-12);
    }

    #[test]
    fn identical_laws_carry_no_information() {
        let p = gaussian([0.1, 0.2, 0.3], spd());
        assert!(gaussian_chernoff(&p, &p).abs() < 1e-12);
        let h = [0.2, 0.5, 0.3];
        assert!(histogram_chernoff(&h, &h).abs() < 1e-12);
    }

    /// The sign convention, against `−ln ∫ p^λ q^(1−λ) dx` by quadrature: 1-D Gaussians of
    /// unequal variance in the first component, identical laws in the other two.
    #[test]
    fn gaussian_exponent_is_minus_log_of_the_integral() {
        let (s1, s2, m2) = (0.3f64, 0.8f64, 0.5f64);
        let cov = |s: f64| Matrix3::from_diagonal(&Vector3::new(s * s, 1.0, 2.0));
        let (p, q) = (
            gaussian([0.0; 3], cov(s1)),
            gaussian([m2, 0.0, 0.0], cov(s2)),
        );
        let pdf = |x: f64, m: f64, s: f64| {
            (-(x - m).powi(2) / (2.0 * s * s)).exp() / (s * (2.0 * std::f64::consts::PI).sqrt())
        };
        for lambda in [0.2, 0.5, 0.7] {
            let dx = 1e-4;
            let integral: f64 = (-100_000..100_000)
                .map(|i| {
                    let x = i as f64 * dx;
                    pdf(x, 0.0, s1).powf(lambda) * pdf(x, m2, s2).powf(1.0 - lambda) * dx
                })
                .sum();
            let k = gaussian_exponent(&p, &q, lambda);
            assert!(
                (k + integral.ln()).abs() < 1e-9,
                "λ {lambda}: {k} vs {}",
                -integral.ln()
            );
        }
    }

    #[test]
    fn bernoulli_histograms_match_hand_computed_values() {
        // Mirror images: λ* = ½ and C = −ln(2 √(0.9 · 0.1)) = −ln 0.6.
        let c = histogram_chernoff(&[0.9, 0.1], &[0.1, 0.9]);
        assert!((c - (-(0.6f64).ln())).abs() < 1e-12, "{c}");
        // One certain outcome: Σ = 0.5^λ for λ < 1, so k(λ) = λ ln 2: C → ln 2 as λ → 1.
        let c = histogram_chernoff(&[0.5, 0.5], &[1.0, 0.0]);
        assert!((c - 2f64.ln()).abs() < 1e-9, "{c}");
    }

    #[test]
    fn chernoff_information_is_symmetric() {
        let (p, q) = ([0.7, 0.2, 0.1], [0.1, 0.3, 0.6]);
        let (a, b) = (histogram_chernoff(&p, &q), histogram_chernoff(&q, &p));
        assert!(a > 0.1 && (a - b).abs() < 1e-12, "{a} {b}");
        let cov2 = Matrix3::from_diagonal(&Vector3::new(0.01, 0.3, 0.1));
        let (g, h) = (gaussian([0.0; 3], spd()), gaussian([0.2, 0.1, -0.3], cov2));
        let (a, b) = (gaussian_chernoff(&g, &h), gaussian_chernoff(&h, &g));
        assert!(a > 0.1 && (a - b).abs() < 1e-12, "{a} {b}");
    }

    #[test]
    fn random_action_information_is_below_the_mean_and_equal_for_equal_actions() {
        let laws = [([0.9, 0.1], [0.1, 0.9]), ([0.5, 0.5], [0.45, 0.55])];
        let per_action: Vec<f64> = laws.iter().map(|(p, q)| histogram_chernoff(p, q)).collect();
        let mean = per_action.iter().sum::<f64>() / 2.0;
        let random =
            random_action_chernoff(2, |a, l| histogram_exponent(&laws[a].0, &laws[a].1, l));
        assert!(
            random < mean - 0.01 && random > per_action[1],
            "{random} {per_action:?}"
        );
        let same = random_action_chernoff(3, |_, l| histogram_exponent(&laws[0].0, &laws[0].1, l));
        assert!((same - per_action[0]).abs() < 1e-12);
    }

    #[test]
    fn fit_recovers_mean_and_covariance_and_smoothing_fills_empty_bins() {
        let pts = [[0.0, 1.0, 2.0], [2.0, 1.0, 0.0]];
        let g = Gaussian3::fit(&pts, 1e-6);
        assert_eq!(g.mean, Vector3::new(1.0, 1.0, 1.0));
        assert!((g.cov[(0, 0)] - (2.0 + 1e-6)).abs() < 1e-12);
        assert!((g.cov[(0, 2)] + 2.0).abs() < 1e-12 && g.cov[(1, 1)] == 1e-6);
        assert_eq!(g.diagonal().cov[(0, 2)], 0.0);
        let h = smoothed_histogram([0, 0, 1], 4);
        assert_eq!(h, vec![2.5 / 5.0, 1.5 / 5.0, 0.5 / 5.0, 0.5 / 5.0]);
        assert!((implied_samples(3f64.ln(), 1.0 / 9.0) - 2.0).abs() < 1e-12);
    }
}
