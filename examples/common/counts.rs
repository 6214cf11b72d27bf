//! Bad-2 counts `(bad, valid)` pooled over scenes and shown as percentages.

/// Each count's bad-2 percentage, two decimals, joined by `separator`.
pub fn percentages(counts: &[(usize, usize)], separator: &str) -> String {
    let shown: Vec<String> = counts
        .iter()
        .map(|(b, n)| format!("{:.2}", 100.0 * *b as f64 / (*n).max(1) as f64))
        .collect();
    shown.join(separator)
}

/// Adds each of a scene's counts to the pool's.
pub fn add(pool: &mut [(usize, usize)], counts: &[(usize, usize)]) {
    for (p, (b, n)) in pool.iter_mut().zip(counts) {
        *p = (p.0 + b, p.1 + n);
    }
}
