//! Softmax along a strided axis — the disparity axis of a cost volume `[B, C, D, H, W]` (or
//! `[B, D, H, W]`), whose lanes are `H·W` apart — with contiguous inner loops.
//!
//! The generic `reduce::softmax` gathers one lane at a time and gives each outer slab
//! (`D·H·W` elements) to one task, so a volume with a single slab runs on one thread. Here each
//! op runs in two parallel passes, both along the contiguous pixel axis:
//! 1. per-pixel lane statistics (softmax: the maximum and `Σ_d exp(x - max)`; backward:
//!    `Σ_d g·y`), one task per tile of [`TILE`] pixels of one slab, which owns that stretch of the
//!    statistics;
//! 2. the output, one task per block of whole rows `(slab, d)`.
//!
//! Per lane the arithmetic is exactly the generic one (maximum, `exp(x - max)` summed in `d`
//! order, division; `exp` is recomputed in pass 2 and gives the same bits), so the results agree
//! with `reduce::softmax` bit for bit.

use crate::tensor::layout::split_at_axis;
use crate::tensor::parallel::for_each_row;
use crate::tensor::{Float, Tensor};
use rayon::prelude::*;

/// Pixels per statistics task (a fixed size, never derived from the thread count).
pub const TILE: usize = 256;

/// Per-pixel statistics `[outer, inner]` of the lanes along `axis`: for every tile of pixels
/// `start..start + len` of a slab, `f(row_offset, stats_a, stats_b)` is called with the flat
/// offset of that tile's first element in row `d = 0` and its two statistics segments;
/// the rows `d` of the tile start at `row_offset + d·inner`.
fn lane_stats<T: Float>(
    shape: &[usize],
    axis: usize,
    init: (T, T),
    f: impl Fn(usize, &mut [T], &mut [T]) + Sync,
) -> (Vec<T>, Vec<T>) {
    let (outer, n, inner) = split_at_axis(shape, axis);
    let (mut a, mut b) = (vec![init.0; outer * inner], vec![init.1; outer * inner]);
    if inner == 0 {
        return (a, b);
    }
    a.par_chunks_mut(inner)
        .zip(b.par_chunks_mut(inner))
        .enumerate()
        .for_each(|(slab, (sa, sb))| {
            sa.par_chunks_mut(TILE)
                .zip(sb.par_chunks_mut(TILE))
                .enumerate()
                .for_each(|(t, (ta, tb))| f(slab * n * inner + t * TILE, ta, tb));
        });
    (a, b)
}

/// `softmax(x)` along `axis`: `exp(x - max) / Σ exp(x - max)` per lane.
pub fn softmax_strided<T: Float>(x: &Tensor<T>, axis: usize) -> Tensor<T> {
    let (_, n, inner) = split_at_axis(x.shape(), axis);
    let xs = x.data();
    let (max, total) = lane_stats(
        x.shape(),
        axis,
        (T::neg_infinity(), T::zero()),
        |at, m, s| {
            let len = m.len();
            let rows = |d: usize| &xs[at + d * inner..at + d * inner + len];
            for d in 0..n {
                m.iter_mut().zip(rows(d)).for_each(|(m, &v)| *m = m.max(v));
            }
            for d in 0..n {
                for ((s, &m), &v) in s.iter_mut().zip(&*m).zip(rows(d)) {
                    *s += (v - m).exp();
                }
            }
        },
    );
    let mut out = Tensor::zeros(x.shape());
    for_each_row(out.data_mut(), inner, |row, dst| {
        let (src, stats) = (&xs[row * inner..], (row / n) * inner);
        let (m, s) = (&max[stats..stats + inner], &total[stats..stats + inner]);
        for ((o, &v), (&m, &s)) in dst.iter_mut().zip(src).zip(m.iter().zip(s)) {
            *o = (v - m).exp() / s;
        }
    });
    out
}

/// Softmax backward along `axis` from the output `y`: `gx = y ⊙ (g - Σ_lane g ⊙ y)`.
pub fn softmax_strided_backward<T: Float>(g: &Tensor<T>, y: &Tensor<T>, axis: usize) -> Tensor<T> {
    assert_eq!(
        g.shape(),
        y.shape(),
        "softmax_strided backward: shapes differ"
    );
    let (_, n, inner) = split_at_axis(y.shape(), axis);
    let (gs, ys) = (g.data(), y.data());
    let (dot, _) = lane_stats(y.shape(), axis, (T::zero(), T::zero()), |at, s, _| {
        for d in 0..n {
            let (gr, yr) = (&gs[at + d * inner..], &ys[at + d * inner..]);
            for ((s, &g), &y) in s.iter_mut().zip(gr).zip(yr) {
                *s += g * y;
            }
        }
    });
    let mut out = Tensor::zeros(y.shape());
    for_each_row(out.data_mut(), inner, |row, dst| {
        let (gr, yr) = (&gs[row * inner..], &ys[row * inner..]);
        let s = &dot[(row / n) * inner..(row / n + 1) * inner];
        for ((o, &s), (&g, &y)) in dst.iter_mut().zip(s).zip(gr.iter().zip(yr)) {
            *o = y * (g - s);
        }
    });
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tensor::reduce::softmax;

    #[test]
    fn agrees_bitwise_with_the_generic_softmax() {
        let x = Tensor::<f32>::from_fn(&[2, 3, 5, 7, 80], |i| {
            ((i * 37 % 101) as f32 * 0.13).sin() * 4.0
        });
        assert_eq!(softmax_strided(&x, 2), softmax(&x, 2));
        let y = softmax(&x, 0);
        assert_eq!(softmax_strided(&x, 0), y);
        assert_eq!(softmax_strided(&x, 4), softmax(&x, 4));
    }
}
