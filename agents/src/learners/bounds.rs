//! The known-ness threshold `m` from the L1 concentration bound of Weissman et al. (2003):
//! for the empirical law `p_hat` of `n` samples over `H` outcomes,
//!
//! ```text
//! P(||p_hat - p||_1 >= epsilon) <= (2^H - 2) exp(-n epsilon^2 / 2)
//! ```
//!
//! so `n >= 2 (ln(2^H - 2) + ln(1 / delta)) / epsilon^2` samples make the L1 error smaller
//! than `epsilon` with probability at least `1 - delta`.

/// The L1 accuracy `epsilon` that defines known-ness unless a run says otherwise.
pub const KNOWN_EPSILON: f64 = 0.5;

/// The failure probability `delta` of the known-ness bound unless a run says otherwise.
pub const KNOWN_DELTA: f64 = 0.1;

/// [`l1_known_threshold`] at the defaults [`KNOWN_EPSILON`] and [`KNOWN_DELTA`]: 46 for the
/// grid's 5 outcomes, 169 for the snake's 27.
pub fn default_known_threshold(n_outcomes: usize) -> f64 {
    l1_known_threshold(n_outcomes, KNOWN_EPSILON, KNOWN_DELTA)
}

/// The smallest `m` with `P(||p_hat - p||_1 >= epsilon) <= delta` for `H` outcomes.
pub fn l1_known_threshold(n_outcomes: usize, epsilon: f64, delta: f64) -> f64 {
    let h = n_outcomes.max(2) as f64;
    // ln(2^H - 2) without overflow for large H.
    let ln_sets = h * std::f64::consts::LN_2 + (1.0 - 2f64.powf(1.0 - h)).ln();
    (2.0 * (ln_sets + (1.0 / delta).ln()) / (epsilon * epsilon)).ceil()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_the_closed_form() {
        // H = 5: ln(30) = 3.4012; delta = 0.1: ln 10 = 2.3026; eps = 0.5: 2 * 5.7038 / 0.25 = 45.6.
        assert_eq!(l1_known_threshold(5, 0.5, 0.1), 46.0);
        assert_eq!(default_known_threshold(5), 46.0);
        assert_eq!(default_known_threshold(27), 169.0);
    }
}
