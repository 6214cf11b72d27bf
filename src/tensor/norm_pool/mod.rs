//! Kernels of the normalisation and pooling ops (spec §1.2, issue 3).
//!
//! Every normalisation views its input `[B, C, ...]` as `[B, C, S]` with `S` the product of the
//! trailing axes, so one code path serves 2-D maps and 3-D volumes:
//! - [`norm`]: statistics over groups of `(b, c)` planes — per channel (BatchNorm) or per plane
//!   (InstanceNorm) — and [`norm::RunningStats`];
//! - [`layer_norm`]: statistics per pixel over the channel axis (Restormer's LayerNorm, §10.2);
//! - [`pool`]: average, max and adaptive-average pooling over up to three spatial axes.
//!
//! Determinism: sums over a plane use fixed chunks of [`CHUNK`] elements combined in chunk order,
//! sums over planes or channels run in index order, and every parallel task writes only outputs it
//! owns (a whole plane, or a fixed span of pixels).

pub mod layer_norm;
pub mod norm;
pub mod pool;

use super::parallel::CHUNK;
use super::Float;
use rayon::prelude::*;
use std::ops::Range;

/// `(B, C, S)` of a shape `[B, C, ...]`: batch, channels and the product of the trailing axes.
/// Panics with `op` and the shape if there are fewer than two axes.
pub fn batch_channel_rest(op: &str, shape: &[usize]) -> (usize, usize, usize) {
    match shape {
        [b, c, rest @ ..] => (*b, *c, rest.iter().product()),
        _ => panic!("{op}: expected an input [B, C, ...], got shape {shape:?}"),
    }
}

/// For each of `planes` consecutive planes of `len` elements, `Σ_k term(plane, range_k)` where the
/// ranges `range_k` cut `0..len` into chunks of [`CHUNK`]. `term` sums its range sequentially in
/// `f64` (see [`crate::tensor::parallel::sum`] for why); the chunks run in parallel and are added
/// in chunk order, so the association depends only on `len`.
pub fn plane_sums(
    planes: usize,
    len: usize,
    term: impl Fn(usize, Range<usize>) -> f64 + Sync,
) -> Vec<f64> {
    let per_plane = len.div_ceil(CHUNK).max(1);
    let partials: Vec<f64> = (0..planes * per_plane)
        .into_par_iter()
        .map(|t| {
            let (plane, k) = (t / per_plane, t % per_plane);
            term(plane, k * CHUNK..((k + 1) * CHUNK).min(len))
        })
        .collect();
    partials.chunks(per_plane).map(|p| p.iter().sum()).collect()
}

/// `Σ_b values[b·C + c]` for every channel `c`, summed over `b` in order (`values` is `[B, C]`).
pub fn sum_over_batch<T: Float>(values: &[T], channels: usize) -> Vec<T> {
    let mut out = vec![T::zero(); channels];
    for row in values.chunks(channels) {
        out.iter_mut().zip(row).for_each(|(o, &v)| *o += v);
    }
    out
}
