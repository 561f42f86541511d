//! Drawing from a categorical law by inversion: the smallest `i` with `u < sum_{j<=i} p_j`.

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
