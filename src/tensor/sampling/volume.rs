//! The stereo cost volumes and their adjoints: the group-wise correlation volume (paper Eq. 1,
//! spec §7) and the all-pairs row correlation `C_A` (paper Eq. 4, spec §11.1).

use super::nchw;
use crate::tensor::gemm::{gemm, MatRef};
use crate::tensor::layout::permute;
use crate::tensor::parallel::for_each_row;
use crate::tensor::{lit, Float, Tensor};
use rayon::prelude::*;

/// The `(B, C, H, W)` shared by two feature maps; panics with both shapes otherwise.
fn pair_dims(op: &str, a: &[usize], b: &[usize]) -> (usize, usize, usize, usize) {
    let dims = nchw(op, a);
    if a != b {
        panic!("{op}: feature maps {a:?} and {b:?} differ in shape");
    }
    dims
}

/// Sizes of a group-wise correlation: `(B, C, H, W)` of the features, channels per group.
fn gwc_dims(fl: &[usize], fr: &[usize], groups: usize) -> ([usize; 4], usize) {
    let (b, c, h, w) = pair_dims("gwc_volume", fl, fr);
    if groups == 0 || c % groups != 0 {
        panic!("gwc_volume: {c} channels of {fl:?} do not split into {groups} groups");
    }
    ([b, c, h, w], c / groups)
}

/// Eq. (1), spec §7: `C(b, g, d, y, x) = (1/N) Σ_{c ∈ group g} fl[b, c, y, x]·fr[b, c, y, x - d]`
/// for `x ≥ d`, and 0 for `x < d`, with `N = C/G` channels per group (groups are contiguous
/// channel ranges). Features `[B, C, H, W]` → volume `[B, G, D, H, W]`, `d = 0..D-1`.
pub fn gwc_volume<T: Float>(
    fl: &Tensor<T>,
    fr: &Tensor<T>,
    groups: usize,
    max_disp: usize,
) -> Tensor<T> {
    let ([b, _, h, w], per) = gwc_dims(fl.shape(), fr.shape(), groups);
    let (hw, n): (usize, T) = (h * w, lit(per as f64));
    let mut out = Tensor::zeros(&[b, groups, max_disp, h, w]);
    // One (b, g) slab [D, H, W] per task; channel sums run in channel order.
    for_each_row(out.data_mut(), max_disp * hw, |bg, slab| {
        let first = bg * per * hw; // (b, g·per) is the flat channel bg·per
        for (d, plane) in slab.chunks_mut(hw).enumerate().take(w) {
            for c in 0..per {
                let (l, r) = (&fl.data()[first + c * hw..], &fr.data()[first + c * hw..]);
                for (y, row) in plane.chunks_mut(w).enumerate() {
                    let (lr, rr) = (&l[y * w..(y + 1) * w], &r[y * w..(y + 1) * w]);
                    for x in d..w {
                        row[x] += lr[x] * rr[x - d];
                    }
                }
            }
            plane.iter_mut().for_each(|v| *v /= n);
        }
    });
    out
}

/// Adjoint of [`gwc_volume`] with respect to both feature maps, given the volume gradient `g`:
/// `gfl[c, y, x] = (1/N) Σ_{d ≤ x} g[g(c), d, y, x]·fr[c, y, x - d]` and
/// `gfr[c, y, x'] = (1/N) Σ_{d < W - x'} g[g(c), d, y, x' + d]·fl[c, y, x' + d]`.
/// Each `(b, g)` block of `N` channel planes of a gradient is gathered by one task.
pub fn gwc_volume_backward<T: Float>(
    g: &Tensor<T>,
    fl: &Tensor<T>,
    fr: &Tensor<T>,
    groups: usize,
    need: [bool; 2],
) -> [Option<Tensor<T>>; 2] {
    let ([b, c, h, w], per) = gwc_dims(fl.shape(), fr.shape(), groups);
    let max_disp = match *g.shape() {
        [b2, g2, d, h2, w2] if [b2, g2, h2, w2] == [b, groups, h, w] => d,
        _ => panic!(
            "gwc_volume backward: gradient {:?} does not fit features {:?}",
            g.shape(),
            fl.shape()
        ),
    };
    let (hw, n): (usize, T) = (h * w, lit(per as f64));
    // `left`: the gradient of fl (partner fr, read at x - d) or of fr (partner fl, read at x + d).
    let grad = |partner: &Tensor<T>, left: bool| {
        let mut out = Tensor::zeros(&[b, c, h, w]);
        for_each_row(out.data_mut(), per * hw, |bg, block| {
            let vol = &g.data()[bg * max_disp * hw..(bg + 1) * max_disp * hw];
            for (ci, plane) in block.chunks_mut(hw).enumerate() {
                let other = &partner.data()[(bg * per + ci) * hw..(bg * per + ci + 1) * hw];
                for (d, gd) in vol.chunks(hw).enumerate().take(w) {
                    for (y, row) in plane.chunks_mut(w).enumerate() {
                        let (gr, orow) = (&gd[y * w..(y + 1) * w], &other[y * w..(y + 1) * w]);
                        if left {
                            (d..w).for_each(|x| row[x] += gr[x] * orow[x - d]);
                        } else {
                            (0..w - d).for_each(|x| row[x] += gr[x + d] * orow[x + d]);
                        }
                    }
                }
                plane.iter_mut().for_each(|v| *v /= n);
            }
        });
        out
    };
    [
        need[0].then(|| grad(fr, true)),
        need[1].then(|| grad(fl, false)),
    ]
}

/// Sizes of an all-pairs correlation: `(B, C, H, W1, W2)`.
fn all_pairs_dims(fl: &[usize], fr: &[usize]) -> (usize, usize, usize, usize, usize) {
    let (b, c, h, w1) = nchw("all_pairs_correlation", fl);
    let (b2, c2, h2, w2) = nchw("all_pairs_correlation", fr);
    if (b, c, h) != (b2, c2, h2) {
        panic!("all_pairs_correlation: feature maps {fl:?} and {fr:?} differ in batch, channels or height");
    }
    (b, c, h, w1, w2)
}

/// The `[C, W]` matrix of row `y` of batch `b` of an NCHW tensor (rows strided by `H·W`).
fn row_features<T>(data: &[T], [b, c, h, w]: [usize; 4], y: usize) -> MatRef<'_, T> {
    MatRef {
        data: &data[b * c * h * w + y * w..],
        rows: c,
        cols: w,
        row_stride: h * w,
        col_stride: 1,
    }
}

/// Eq. (4), spec §11.1: `C_A[b, y, x, x'] = Σ_c fl[b, c, y, x]·fr[b, c, y, x']`, unnormalised
/// (no `1/√C`, as IGEV). Features `[B, C, H, W1]`, `[B, C, H, W2]` → `[B, H, W1, W2]`; per row
/// `(b, y)` this is the product `Flᵀ·Fr` of its `[C, W]` feature matrices, one task per row.
pub fn all_pairs_correlation<T: Float>(fl: &Tensor<T>, fr: &Tensor<T>) -> Tensor<T> {
    let (b, c, h, w1, w2) = all_pairs_dims(fl.shape(), fr.shape());
    let mut out = Tensor::zeros(&[b, h, w1, w2]);
    if w1 * w2 > 0 {
        out.data_mut()
            .par_chunks_mut(w1 * w2)
            .enumerate()
            .for_each(|(by, dst)| {
                let (bi, y) = (by / h, by % h);
                let l = row_features(fl.data(), [bi, c, h, w1], y);
                let r = row_features(fr.data(), [bi, c, h, w2], y);
                gemm(l.t(), r, dst, false);
            });
    }
    out
}

/// Adjoint of [`all_pairs_correlation`]: per row `(b, y)`, `gFl = Fr·gᵀ` and `gFr = Fl·g`
/// (`[C, W]` each), computed into `[B, H, C, W]` row blocks and permuted to `[B, C, H, W]`.
pub fn all_pairs_correlation_backward<T: Float>(
    g: &Tensor<T>,
    fl: &Tensor<T>,
    fr: &Tensor<T>,
    need: [bool; 2],
) -> [Option<Tensor<T>>; 2] {
    let (b, c, h, w1, w2) = all_pairs_dims(fl.shape(), fr.shape());
    if g.shape() != [b, h, w1, w2] {
        panic!(
            "all_pairs_correlation backward: gradient {:?} does not fit {:?}, {:?}",
            g.shape(),
            fl.shape(),
            fr.shape()
        );
    }
    let g_row = |by: usize| MatRef::row_major(&g.data()[by * w1 * w2..], w1, w2);
    let gfl = need[0].then(|| {
        row_products([b, h, c, w1], |by, dst| {
            let fr_row = row_features(fr.data(), [by / h, c, h, w2], by % h);
            gemm(fr_row, g_row(by).t(), dst, false);
        })
    });
    let gfr = need[1].then(|| {
        row_products([b, h, c, w2], |by, dst| {
            let fl_row = row_features(fl.data(), [by / h, c, h, w1], by % h);
            gemm(fl_row, g_row(by), dst, false);
        })
    });
    [gfl, gfr]
}

/// A `[B, C, H, W]` tensor whose `[C, W]` row block of each `(b, y)` is written by
/// `fill(b·H + y, block)` (one task per row, into a `[B, H, C, W]` buffer that is then permuted).
fn row_products<T: Float>(
    [b, h, c, w]: [usize; 4],
    fill: impl Fn(usize, &mut [T]) + Sync,
) -> Tensor<T> {
    let mut rows = Tensor::zeros(&[b, h, c, w]);
    if c * w > 0 {
        rows.data_mut()
            .par_chunks_mut(c * w)
            .enumerate()
            .for_each(|(by, dst)| fill(by, dst));
    }
    permute(&rows, &[0, 2, 1, 3])
}
