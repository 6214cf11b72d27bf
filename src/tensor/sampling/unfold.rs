//! The 3×3 unfold with zero padding (spec §1.2, used by the context upsampling of §14.1) and its
//! adjoint. `x [B, C, H, W]` → `[B, 9C, H, W]` with channel `9c + 3(dy+1) + (dx+1)` holding
//! `x[c, y+dy, x+dx]` (0 outside the image): `F.unfold(x, 3, padding=1)` viewed as 4-D.

use super::nchw;
use crate::tensor::parallel::for_each_row;
use crate::tensor::{Float, Tensor};

/// The offset `(dy, dx)` of tap `k = 3(dy+1) + (dx+1)`.
fn offset(k: usize) -> (isize, isize) {
    ((k / 3) as isize - 1, (k % 3) as isize - 1)
}

/// `src[i + d]` for `i + d` inside `0..n`, as an index.
fn shifted(i: usize, d: isize, n: usize) -> Option<usize> {
    let j = i as isize + d;
    (j >= 0 && (j as usize) < n).then_some(j as usize)
}

/// Forward: `[B, C, H, W]` → `[B, 9C, H, W]`. Each input plane fills its own block of 9 planes.
pub fn unfold3x3<T: Float>(x: &Tensor<T>) -> Tensor<T> {
    let (b, c, h, w) = nchw("unfold3x3", x.shape());
    let mut out = Tensor::zeros(&[b, 9 * c, h, w]);
    for_each_row(out.data_mut(), 9 * h * w, |p, block| {
        let src = &x.data()[p * h * w..(p + 1) * h * w];
        for (k, plane) in block.chunks_mut(h * w).enumerate() {
            let (dy, dx) = offset(k);
            for (y, row) in plane.chunks_mut(w).enumerate() {
                let Some(sy) = shifted(y, dy, h) else {
                    continue;
                };
                let src_row = &src[sy * w..(sy + 1) * w];
                for (xo, o) in row.iter_mut().enumerate() {
                    if let Some(sx) = shifted(xo, dx, w) {
                        *o = src_row[sx];
                    }
                }
            }
        }
    });
    out
}

/// Adjoint: `gx[c, y, x] = Σ_k g[9c + k, y - dy_k, x - dx_k]` (taps inside the image), summed
/// in `k` order; each input-gradient plane is gathered by one task.
pub fn unfold3x3_backward<T: Float>(g: &Tensor<T>, in_shape: &[usize]) -> Tensor<T> {
    let (b, c, h, w) = nchw("unfold3x3", in_shape);
    if g.shape() != [b, 9 * c, h, w] {
        panic!(
            "unfold3x3 backward: gradient {:?} does not fit input {in_shape:?}",
            g.shape()
        );
    }
    let mut gx = Tensor::zeros(in_shape);
    for_each_row(gx.data_mut(), h * w, |p, plane| {
        let block = &g.data()[p * 9 * h * w..(p + 1) * 9 * h * w];
        for (k, gk) in block.chunks(h * w).enumerate() {
            let (dy, dx) = offset(k);
            for (y, row) in plane.chunks_mut(w).enumerate() {
                let Some(gy) = shifted(y, -dy, h) else {
                    continue;
                };
                let g_row = &gk[gy * w..(gy + 1) * w];
                for (xi, o) in row.iter_mut().enumerate() {
                    if let Some(gx) = shifted(xi, -dx, w) {
                        *o += g_row[gx];
                    }
                }
            }
        }
    });
    gx
}
