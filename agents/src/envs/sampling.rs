//! Drawing from a categorical law by inversion (the smallest `i` with `u < sum_{j<=i} p_j`),
//! and from the standard normal by Box-Muller.

use rand::Rng;

/// The index drawn by the uniform number `u` in `[0, 1)`; the last index if rounding leaves
/// the cumulative sum below `u`.
pub fn categorical(probs: &[f64], u: f64) -> usize {
    let mut acc = 0.0;
    for (i, &p) in probs.iter().enumerate() {
        acc += p;
        if u < acc {
            return i;
        }
    }
    probs.len().saturating_sub(1)
}

/// A standard normal draw: `sqrt(-2 ln u) cos(2 pi v)` for uniform `u, v` (Box-Muller).
pub fn standard_normal(rng: &mut impl Rng) -> f64 {
    let (u, v): (f64, f64) = (rng.random::<f64>().max(1e-300), rng.random());
    (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
}
