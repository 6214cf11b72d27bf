//! Seeded random tensors (ChaCha8), identical on every machine and thread count.

use super::{Float, Tensor};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A reproducible random number generator.
pub type SeededRng = ChaCha8Rng;

/// A generator from a 64-bit seed.
pub fn rng(seed: u64) -> SeededRng {
    ChaCha8Rng::seed_from_u64(seed)
}

/// Uniform samples in `[lo, hi)`, drawn sequentially so that the result depends only on the seed.
pub fn uniform<T: Float>(shape: &[usize], lo: f64, hi: f64, rng: &mut SeededRng) -> Tensor<T> {
    let n = super::shape::numel(shape);
    let data = (0..n)
        .map(|_| T::from_f64_lossy(rng.gen_range(lo..hi)))
        .collect();
    Tensor::new(shape, data)
}

/// Standard normal samples (Box–Muller), drawn sequentially.
pub fn normal<T: Float>(shape: &[usize], rng: &mut SeededRng) -> Tensor<T> {
    let n = super::shape::numel(shape);
    let data = (0..n)
        .map(|_| {
            let u1: f64 = 1.0 - rng.gen::<f64>(); // in (0, 1], so ln is finite
            let u2: f64 = rng.gen();
            T::from_f64_lossy((-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos())
        })
        .collect();
    Tensor::new(shape, data)
}

/// A seed for one named stream and index of a run seeded by `seed` (SplitMix64 over the parts):
/// `derive_seed(s, &[STREAM, i])` gives independent generators per stream and index, so that any
/// worker can draw the numbers of item `i` without shared state.
pub fn derive_seed(seed: u64, parts: &[u64]) -> u64 {
    let mix = |mut z: u64| {
        z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    };
    parts.iter().fold(mix(seed), |h, &p| mix(h ^ mix(p)))
}
