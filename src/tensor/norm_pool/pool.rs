//! Pooling kernels over the trailing 1–3 spatial axes of `[B, C, ...]` (spec §1.2): average pooling
//! with zero padding counted in the divisor (PyTorch's `count_include_pad=True`, `ceil_mode=False`),
//! max pooling, and adaptive average pooling. A lower-rank pool is the 3-D one with leading
//! spatial axes of size 1, so one loop serves 2-D and 3-D.
//!
//! Every `(b, c)` plane is one task: the forward writes its output plane and the backward its
//! input-gradient plane, scattering serially inside — no two tasks ever write the same element.

use crate::tensor::{Float, Tensor};
use rayon::prelude::*;
use std::ops::Range;

/// What an average divides its window sum by.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Divisor {
    /// The full kernel volume, padding included (`count_include_pad=True`).
    Kernel(usize),
    /// The number of input elements in the window (adaptive pooling's bins).
    Window,
}

/// Which input elements each output element of a pool reads: along every spatial axis, output `o`
/// reads an input range (already clipped to the input), and the divisor of an average.
#[derive(Clone, Debug)]
pub struct PoolGeometry {
    in_shape: Vec<usize>,
    out_shape: Vec<usize>,
    /// Per padded spatial axis (depth, height, width): the window range of every output index.
    windows: [Vec<Range<usize>>; 3],
    divisor: Divisor,
}

impl PoolGeometry {
    /// A sliding window of `kernel`, `stride`, symmetric zero `padding` per spatial axis: output
    /// size `floor((n + 2p - k)/s) + 1`, window `o·s - p .. o·s - p + k`. Divides by the kernel
    /// volume. Panics with `op` and the shapes on an inconsistent argument.
    pub fn sliding(
        op: &str,
        in_shape: &[usize],
        kernel: &[usize],
        stride: &[usize],
        padding: &[usize],
    ) -> Self {
        let rank = kernel.len();
        let spatial = spatial_axes(op, in_shape, rank);
        if stride.len() != rank || padding.len() != rank {
            panic!(
                "{op}: kernel {kernel:?}, stride {stride:?}, padding {padding:?} differ in length"
            );
        }
        let mut out_shape = in_shape[..2].to_vec();
        let axes: Vec<Vec<Range<usize>>> = (0..rank)
            .map(|a| {
                let (n, k, s, p) = (spatial[a], kernel[a], stride[a], padding[a]);
                if k == 0 || s == 0 || 2 * p > k || n + 2 * p < k {
                    panic!(
                        "{op}: kernel {kernel:?}, stride {stride:?}, padding {padding:?} do not \
                         fit input {in_shape:?} (need k, s > 0, p <= k/2, n + 2p >= k)"
                    );
                }
                let out = (n + 2 * p - k) / s + 1;
                out_shape.push(out);
                (0..out)
                    .map(|o| (o * s).saturating_sub(p)..(o * s + k - p).min(n))
                    .collect()
            })
            .collect();
        let volume = kernel.iter().product();
        Self::from_axes(in_shape, out_shape, axes, Divisor::Kernel(volume))
    }

    /// Adaptive average pooling to `output` per spatial axis: bin `i` of an axis of length `L`
    /// pooled to `O` reads `floor(i·L/O) .. ceil((i+1)·L/O)` and divides by its size.
    pub fn adaptive(op: &str, in_shape: &[usize], output: &[usize]) -> Self {
        let spatial = spatial_axes(op, in_shape, output.len());
        if output.contains(&0) || spatial.contains(&0) {
            panic!("{op}: cannot pool input {in_shape:?} to {output:?}");
        }
        let mut out_shape = in_shape[..2].to_vec();
        out_shape.extend_from_slice(output);
        let axes = spatial.iter().zip(output).map(|(&l, &o)| {
            (0..o)
                .map(|i| i * l / o..((i + 1) * l).div_ceil(o))
                .collect()
        });
        Self::from_axes(in_shape, out_shape, axes.collect(), Divisor::Window)
    }

    fn from_axes(
        in_shape: &[usize],
        out_shape: Vec<usize>,
        axes: Vec<Vec<Range<usize>>>,
        divisor: Divisor,
    ) -> Self {
        // Missing leading axes have size 1: one window holding index 0.
        let mut windows: [Vec<Range<usize>>; 3] =
            std::array::from_fn(|_| std::iter::once(0..1).collect());
        let lead = 3 - axes.len();
        for (a, w) in axes.into_iter().enumerate() {
            windows[lead + a] = w;
        }
        Self {
            in_shape: in_shape.to_vec(),
            out_shape,
            windows,
            divisor,
        }
    }

    /// Shape of the pooled output.
    pub fn out_shape(&self) -> &[usize] {
        &self.out_shape
    }

    /// Shape of the input.
    pub fn in_shape(&self) -> &[usize] {
        &self.in_shape
    }

    /// Input `(H, W)` of the padded 3-D view (depth is implied by the plane size).
    fn in_hw(&self) -> (usize, usize) {
        let r = self.in_shape.len();
        let w = self.in_shape[r - 1];
        let h = if r >= 4 { self.in_shape[r - 2] } else { 1 };
        (h, w)
    }

    /// Elements of one input plane and of one output plane.
    fn plane_sizes(&self) -> (usize, usize) {
        let size = |s: &[usize]| s[2..].iter().product::<usize>();
        (size(&self.in_shape), size(&self.out_shape))
    }

    /// Calls `f(output index, window input indices)` for every output element of a plane, in
    /// row-major order; the window indices are visited depth, row, column.
    fn for_each_window(&self, mut f: impl FnMut(usize, &mut dyn Iterator<Item = usize>)) {
        let (h, w) = self.in_hw();
        let [wd, wh, ww] = &self.windows;
        let mut o = 0;
        for rd in wd {
            for rh in wh {
                for rw in ww {
                    let mut window = rd.clone().flat_map(|d| {
                        rh.clone()
                            .flat_map(move |y| rw.clone().map(move |x| (d * h + y) * w + x))
                    });
                    f(o, &mut window);
                    o += 1;
                }
            }
        }
    }

    /// `1/divisor` for a window of `len` inputs.
    fn scale<T: Float>(&self, len: usize) -> T {
        let d = match self.divisor {
            Divisor::Kernel(v) => v,
            Divisor::Window => len,
        };
        T::from_usize(d)
            .expect("window size fits the float type")
            .recip()
    }

    /// Number of input elements of window `o` of a plane.
    fn window_len(&self, o: usize) -> usize {
        let [wd, wh, ww] = &self.windows;
        let (nh, nw) = (wh.len(), ww.len());
        let (d, y, x) = (o / (nh * nw), (o / nw) % nh, o % nw);
        wd[d].len() * wh[y].len() * ww[x].len()
    }
}

/// The spatial sizes of `[B, C, spatial…]` with `rank` spatial axes (1–3).
fn spatial_axes<'a>(op: &str, in_shape: &'a [usize], rank: usize) -> &'a [usize] {
    if !(1..=3).contains(&rank) || in_shape.len() != rank + 2 {
        panic!("{op}: expected an input [B, C] + {rank} spatial axes, got shape {in_shape:?}");
    }
    &in_shape[2..]
}

/// Average pooling: each output is the sum of its window divided per [`Divisor`].
pub fn avg_pool<T: Float>(x: &Tensor<T>, geom: &PoolGeometry) -> Tensor<T> {
    assert_eq!(
        x.shape(),
        geom.in_shape(),
        "avg_pool: input shape differs from the geometry's"
    );
    let (ip, op) = geom.plane_sizes();
    let mut out = Tensor::zeros(geom.out_shape());
    out.data_mut()
        .par_chunks_mut(op.max(1))
        .zip(x.data().par_chunks(ip.max(1)))
        .for_each(|(o_plane, x_plane)| {
            geom.for_each_window(|o, window| {
                let sum = window.fold(T::zero(), |a, i| a + x_plane[i]);
                o_plane[o] = sum * geom.scale::<T>(geom.window_len(o));
            });
        });
    out
}

/// Backward of [`avg_pool`]: every input of window `o` receives `g[o]/divisor`.
pub fn avg_pool_backward<T: Float>(g: &Tensor<T>, geom: &PoolGeometry) -> Tensor<T> {
    let (ip, op) = geom.plane_sizes();
    let mut gx = Tensor::zeros(geom.in_shape());
    gx.data_mut()
        .par_chunks_mut(ip.max(1))
        .zip(g.data().par_chunks(op.max(1)))
        .for_each(|(gx_plane, g_plane)| {
            geom.for_each_window(|o, window| {
                let share = g_plane[o] * geom.scale::<T>(geom.window_len(o));
                window.for_each(|i| gx_plane[i] += share);
            });
        });
    gx
}

/// Max pooling over the clipped windows (padding never wins). Returns the maxima and, per output,
/// the index within its plane of the first maximum in scan order (PyTorch's rule: `v > best ||
/// isnan(v)` replaces, so a NaN propagates).
pub fn max_pool<T: Float>(x: &Tensor<T>, geom: &PoolGeometry) -> (Tensor<T>, Vec<usize>) {
    assert_eq!(
        x.shape(),
        geom.in_shape(),
        "max_pool: input shape differs from the geometry's"
    );
    let (ip, op) = geom.plane_sizes();
    let mut out = Tensor::zeros(geom.out_shape());
    let mut argmax = vec![0usize; out.len()];
    out.data_mut()
        .par_chunks_mut(op.max(1))
        .zip(argmax.par_chunks_mut(op.max(1)))
        .zip(x.data().par_chunks(ip.max(1)))
        .for_each(|((o_plane, a_plane), x_plane)| {
            geom.for_each_window(|o, window| {
                let (mut best, mut at) = (T::neg_infinity(), None);
                for i in window {
                    let v = x_plane[i];
                    if at.is_none() || v > best || v.is_nan() {
                        (best, at) = (v, Some(i));
                    }
                }
                o_plane[o] = best;
                a_plane[o] = at.expect("every pooling window holds an input");
            });
        });
    (out, argmax)
}

/// Backward of [`max_pool`]: `g[o]` goes to the input at `argmax[o]` of the same plane.
pub fn max_pool_backward<T: Float>(
    g: &Tensor<T>,
    argmax: &[usize],
    geom: &PoolGeometry,
) -> Tensor<T> {
    let (ip, op) = geom.plane_sizes();
    let mut gx = Tensor::zeros(geom.in_shape());
    gx.data_mut()
        .par_chunks_mut(ip.max(1))
        .zip(g.data().par_chunks(op.max(1)))
        .zip(argmax.par_chunks(op.max(1)))
        .for_each(|((gx_plane, g_plane), a_plane)| {
            for (&gv, &i) in g_plane.iter().zip(a_plane) {
                gx_plane[i] += gv;
            }
        });
    gx
}
