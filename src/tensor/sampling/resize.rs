//! Bilinear and nearest resizing of NCHW tensors (spec §1.2), as `F.interpolate` computes them,
//! and their adjoints. Each `(n, c)` plane is one unit of work: the forward writes its output
//! plane, the backward scatters into its own gradient plane.

use super::nchw;
use crate::tensor::parallel::for_each_row;
use crate::tensor::{lit, Float, Tensor};

/// One output coordinate along an axis reads `w0·in[i0] + w1·in[i1]`.
#[derive(Clone, Copy, Debug)]
pub struct Tap<T> {
    /// Index of the first input sample read.
    pub i0: usize,
    /// Index of the second input sample read (equal to `i0` at the edge).
    pub i1: usize,
    /// Weight of `in[i0]`.
    pub w0: T,
    /// Weight of `in[i1]`.
    pub w1: T,
}

/// The bilinear taps of an axis resized from `n_in` to `n_out` (torch's
/// `area_pixel_compute_source_index`):
/// * `align_corners`: `src = dst·(n_in - 1)/(n_out - 1)` (0 when `n_out = 1`);
/// * otherwise: `src = max((dst + 0.5)·n_in/n_out - 0.5, 0)`;
///
/// then `i0 = floor(src)`, `i1 = min(i0 + 1, n_in - 1)`, `w1 = src - i0`, `w0 = 1 - w1`.
pub fn linear_taps<T: Float>(n_in: usize, n_out: usize, align_corners: bool) -> Vec<Tap<T>> {
    let (fin, fout): (T, T) = (lit(n_in as f64), lit(n_out as f64));
    let scale = match (align_corners, n_out > 1) {
        (true, true) => (fin - T::one()) / (fout - T::one()),
        (true, false) => T::zero(),
        (false, _) => fin / fout,
    };
    let half: T = lit(0.5);
    (0..n_out)
        .map(|dst| {
            let d: T = lit(dst as f64);
            let src = if align_corners {
                scale * d
            } else {
                (scale * (d + half) - half).max(T::zero())
            };
            let i0 = (src.floor().to_f64_exact() as usize).min(n_in - 1);
            let i1 = (i0 + 1).min(n_in - 1);
            let w1 = src - lit(i0 as f64);
            Tap {
                i0,
                i1,
                w0: T::one() - w1,
                w1,
            }
        })
        .collect()
}

/// The source index of every output position of a nearest resize from `n_in` to `n_out`, as
/// torch's `nearest_idx`: identity for equal sizes, `dst >> 1` for an exact doubling, otherwise
/// `min(floor(dst · (n_in/n_out)), n_in - 1)` evaluated in `f32` like torch. For an exact integer
/// factor `f` this is `floor(dst/f)` (spec §1.2).
pub fn nearest_indices(n_in: usize, n_out: usize) -> Vec<usize> {
    let scale = n_in as f32 / n_out as f32;
    (0..n_out)
        .map(|dst| {
            if n_out == n_in {
                dst
            } else if n_out == 2 * n_in {
                dst >> 1
            } else {
                ((dst as f32 * scale).floor() as usize).min(n_in - 1)
            }
        })
        .collect()
}

/// Checks the sizes of a resize and returns the input's `(N, C, H, W)`.
fn resize_dims(op: &str, shape: &[usize], out_h: usize, out_w: usize) -> [usize; 4] {
    let (n, c, h, w) = nchw(op, shape);
    if (h == 0 || w == 0) && out_h * out_w > 0 {
        panic!("{op}: cannot resize an empty plane of shape {shape:?} to {out_h}x{out_w}");
    }
    [n, c, h, w]
}

/// Bilinear resize of `x [N, C, H, W]` to `[N, C, out_h, out_w]`
/// (`F.interpolate(mode="bilinear", align_corners)`):
/// `out = wy0·(wx0·x[y0, x0] + wx1·x[y0, x1]) + wy1·(wx0·x[y1, x0] + wx1·x[y1, x1])`.
pub fn bilinear<T: Float>(x: &Tensor<T>, out_h: usize, out_w: usize, align: bool) -> Tensor<T> {
    let [n, c, h, w] = resize_dims("interpolate_bilinear", x.shape(), out_h, out_w);
    let mut out = Tensor::zeros(&[n, c, out_h, out_w]);
    if out.is_empty() {
        return out;
    }
    let (ty, tx) = (
        linear_taps::<T>(h, out_h, align),
        linear_taps::<T>(w, out_w, align),
    );
    for_each_row(out.data_mut(), out_h * out_w, |p, plane| {
        let src = &x.data()[p * h * w..(p + 1) * h * w];
        for (row, ty) in plane.chunks_mut(out_w).zip(&ty) {
            let (r0, r1) = (&src[ty.i0 * w..], &src[ty.i1 * w..]);
            for (o, tx) in row.iter_mut().zip(&tx) {
                *o = ty.w0 * (tx.w0 * r0[tx.i0] + tx.w1 * r0[tx.i1])
                    + ty.w1 * (tx.w0 * r1[tx.i0] + tx.w1 * r1[tx.i1]);
            }
        }
    });
    out
}

/// Adjoint of [`bilinear`]: the gradient `[N, C, H, W]` of the input from the output gradient
/// `g [N, C, out_h, out_w]`. Each output pixel adds its four weighted shares into its own plane.
pub fn bilinear_backward<T: Float>(g: &Tensor<T>, in_shape: &[usize], align: bool) -> Tensor<T> {
    let (_, _, out_h, out_w) = nchw("interpolate_bilinear backward", g.shape());
    let [_, _, h, w] = resize_dims("interpolate_bilinear", in_shape, out_h, out_w);
    let mut gx = Tensor::zeros(in_shape);
    if g.is_empty() {
        return gx;
    }
    let (ty, tx) = (
        linear_taps::<T>(h, out_h, align),
        linear_taps::<T>(w, out_w, align),
    );
    for_each_row(gx.data_mut(), h * w, |p, plane| {
        let src = &g.data()[p * out_h * out_w..(p + 1) * out_h * out_w];
        for (row, ty) in src.chunks(out_w).zip(&ty) {
            for (&v, tx) in row.iter().zip(&tx) {
                let (top, bottom) = (ty.w0 * v, ty.w1 * v);
                plane[ty.i0 * w + tx.i0] += tx.w0 * top;
                plane[ty.i0 * w + tx.i1] += tx.w1 * top;
                plane[ty.i1 * w + tx.i0] += tx.w0 * bottom;
                plane[ty.i1 * w + tx.i1] += tx.w1 * bottom;
            }
        }
    });
    gx
}

/// Nearest resize of `x [N, C, H, W]` to `[N, C, out_h, out_w]` (`F.interpolate(mode="nearest")`):
/// `out[y, x] = in[iy(y), ix(x)]` with the indices of [`nearest_indices`].
pub fn nearest<T: Float>(x: &Tensor<T>, out_h: usize, out_w: usize) -> Tensor<T> {
    let [n, c, h, w] = resize_dims("interpolate_nearest", x.shape(), out_h, out_w);
    let mut out = Tensor::zeros(&[n, c, out_h, out_w]);
    if out.is_empty() {
        return out;
    }
    let (iy, ix) = (nearest_indices(h, out_h), nearest_indices(w, out_w));
    for_each_row(out.data_mut(), out_h * out_w, |p, plane| {
        let src = &x.data()[p * h * w..(p + 1) * h * w];
        for (row, &sy) in plane.chunks_mut(out_w).zip(&iy) {
            let src_row = &src[sy * w..(sy + 1) * w];
            row.iter_mut()
                .zip(&ix)
                .for_each(|(o, &sx)| *o = src_row[sx]);
        }
    });
    out
}

/// Adjoint of [`nearest`]: every input pixel receives the sum of the output gradients that read it.
pub fn nearest_backward<T: Float>(g: &Tensor<T>, in_shape: &[usize]) -> Tensor<T> {
    let (_, _, out_h, out_w) = nchw("interpolate_nearest backward", g.shape());
    let [_, _, h, w] = resize_dims("interpolate_nearest", in_shape, out_h, out_w);
    let mut gx = Tensor::zeros(in_shape);
    if g.is_empty() {
        return gx;
    }
    let (iy, ix) = (nearest_indices(h, out_h), nearest_indices(w, out_w));
    for_each_row(gx.data_mut(), h * w, |p, plane| {
        let src = &g.data()[p * out_h * out_w..(p + 1) * out_h * out_w];
        for (row, &sy) in src.chunks(out_w).zip(&iy) {
            let dst = &mut plane[sy * w..(sy + 1) * w];
            row.iter().zip(&ix).for_each(|(&v, &sx)| dst[sx] += v);
        }
    });
    gx
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn align_corners_keeps_the_corners() {
        let x = Tensor::<f64>::new(&[1, 1, 2, 2], vec![0., 1., 2., 3.]);
        let y = bilinear(&x, 3, 3, true);
        assert_eq!(y.data(), &[0., 0.5, 1., 1., 1.5, 2., 2., 2.5, 3.]);
    }

    #[test]
    fn nearest_repeats_by_integer_factors() {
        assert_eq!(nearest_indices(3, 6), vec![0, 0, 1, 1, 2, 2]);
        assert_eq!(nearest_indices(2, 8), vec![0, 0, 0, 0, 1, 1, 1, 1]);
        assert_eq!(nearest_indices(5, 3), vec![0, 1, 3]);
    }
}
