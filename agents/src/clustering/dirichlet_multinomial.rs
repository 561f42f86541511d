//! The collapsed Dirichlet-multinomial: the marginal likelihood of outcome counts when the
//! categorical law behind them is integrated out under a symmetric `Dirichlet(beta)` prior.
//!
//! For counts `n_1..n_H` with total `n` (Eq. DM):
//!
//! ```text
//! ln p(n | beta) = ln G(H beta) - ln G(H beta + n) + sum_o [ln G(beta + n_o) - ln G(beta)]
//! ```
//!
//! and the predictive of new counts `x` given earlier counts `N` of the same law is the ratio
//! `p(N + x) / p(N)`, which is what the clustering of [`crate::clustering::CrpClustering`] scores (with one new
//! count it is the posterior mean `(beta + N_o) / (H beta + N)`). Counts may be
//! real (weighted sources), so everything is in terms of `ln G`, the log-Gamma function.

/// `ln G(x)` for `x > 0`, by the Lanczos approximation (g = 7, 9 terms; relative error below
/// `1e-13` over the range used here), with the reflection formula below 0.5.
pub fn ln_gamma(x: f64) -> f64 {
    const G: f64 = 7.0;
    const C: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if x < 0.5 {
        // G(x) G(1 - x) = pi / sin(pi x).
        let pi = std::f64::consts::PI;
        return (pi / (pi * x).sin()).ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let mut a = C[0];
    let t = x + G + 0.5;
    for (i, &c) in C.iter().enumerate().skip(1) {
        a += c / (x + i as f64);
    }
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + a.ln()
}

/// `ln p(n | beta)` of one outcome-count row (Eq. DM), dropping nothing.
pub fn ln_marginal(row: &[f64], beta: f64) -> f64 {
    let h = row.len() as f64;
    let n: f64 = row.iter().sum();
    let mut out = ln_gamma(h * beta) - ln_gamma(h * beta + n);
    for &c in row {
        if c > 0.0 {
            out += ln_gamma(beta + c) - ln_gamma(beta);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ln_gamma_matches_factorials_and_half_integers() {
        for n in 1..30u32 {
            let fact: f64 = (1..n).map(|i| (i as f64).ln()).sum();
            assert!(
                (ln_gamma(n as f64) - fact).abs() < 1e-10 * fact.max(1.0),
                "n = {n}"
            );
        }
        // G(1/2) = sqrt(pi); G(0.1) = 9.513507698668732.
        assert!((ln_gamma(0.5) - std::f64::consts::PI.sqrt().ln()).abs() < 1e-12);
        assert!((ln_gamma(0.1) - 9.513_507_698_668_732f64.ln()).abs() < 1e-12);
    }
}
