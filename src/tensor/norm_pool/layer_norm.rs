//! LayerNorm over the channel axis of `x [B, C, S]`, per pixel `(b, s)`, as Restormer applies it to
//! NCHW maps (spec §10.2, §12.3; Restormer `restormer_arch.py`):
//! - with bias (`WithBias_LayerNorm`): `y = (x - μ)·ρ·γ + β`;
//! - bias-free (`BiasFree_LayerNorm`): `y = x·ρ·γ` — the mean is NOT subtracted from `x`, though
//!   the variance is still the centred one;
//!
//! where `μ`, `σ²` are the mean and biased variance over the `C` channels of the pixel and
//! `ρ = 1/sqrt(σ² + 1e-5)`.

use super::norm::{NormDims, EPS};
use super::plane_sums;
use super::sum_over_batch;
use crate::tensor::parallel::{for_each_row, CHUNK};
use crate::tensor::{lit, Float, Tensor};
use rayon::prelude::*;
use std::ops::Range;

/// For every pixel `i = b·S + s`, `out[i] = Σ_c term(b, c, s)`, summed over `c` in order. `term`
/// adds channel `c` of a span of pixels `s ∈ range` of sample `b` into `acc`; pixels are handed out
/// in fixed spans of [`CHUNK`], one task each.
fn over_channels<T: Float>(
    dims: NormDims,
    term: impl Fn(usize, usize, Range<usize>, &mut [T]) + Sync,
) -> Vec<T> {
    let (s, c) = (dims.spatial, dims.channels);
    let mut out = vec![T::zero(); dims.batch * s];
    out.par_chunks_mut(CHUNK)
        .enumerate()
        .for_each(|(k, chunk)| {
            let (start, end) = (k * CHUNK, k * CHUNK + chunk.len());
            let mut pos = start;
            while pos < end {
                let (b, s0) = (pos / s, pos % s);
                let s1 = s.min(s0 + end - pos);
                let acc = &mut chunk[pos - start..pos - start + (s1 - s0)];
                (0..c).for_each(|ch| term(b, ch, s0..s1, acc));
                pos += s1 - s0;
            }
        });
    out
}

/// Per-pixel `(μ, ρ)` over channels, each `[B·S]`, in two passes (mean, then `Σ (x - μ)²`).
pub fn channel_moments<T: Float>(x: &Tensor<T>, dims: NormDims) -> (Vec<T>, Vec<T>) {
    let (s, c, xd) = (dims.spatial, dims.channels, x.data());
    let n = T::from_usize(c).expect("channel count fits the float type");
    let row = |b: usize, ch: usize, r: Range<usize>| &xd[(b * c + ch) * s..][r];
    let mut mean = over_channels(dims, |b, ch, r, acc: &mut [T]| {
        acc.iter_mut()
            .zip(row(b, ch, r))
            .for_each(|(a, &v)| *a += v)
    });
    mean.iter_mut().for_each(|m| *m /= n);
    let eps: T = lit(EPS);
    let mut rstd = over_channels(dims, |b, ch, r, acc: &mut [T]| {
        let ms = &mean[b * s..][r.clone()];
        for ((a, &v), &m) in acc.iter_mut().zip(row(b, ch, r)).zip(ms) {
            *a += (v - m) * (v - m);
        }
    });
    rstd.iter_mut()
        .for_each(|v| *v = (*v / n + eps).sqrt().recip());
    (mean, rstd)
}

/// `x̂ = (x - μ)·ρ` (with bias) or `x·ρ` (bias-free): the normalised value before `γ`, `β`.
fn normalized<T: Float>(v: T, m: T, r: T, centred: bool) -> T {
    if centred {
        (v - m) * r
    } else {
        v * r
    }
}

/// The forward: `y = x̂·γ_c + β_c` (module doc); `bias = None` is the bias-free variant.
pub fn channel_normalize<T: Float>(
    x: &Tensor<T>,
    dims: NormDims,
    mean: &[T],
    rstd: &[T],
    weight: &[T],
    bias: Option<&[T]>,
) -> Tensor<T> {
    let (s, c, xd) = (dims.spatial, dims.channels, x.data());
    let mut out = Tensor::zeros(x.shape());
    for_each_row(out.data_mut(), s, |p, row| {
        let (b, ch) = (p / c, p % c);
        let (w, beta) = (weight[ch], bias.map_or(T::zero(), |bs| bs[ch]));
        let stats = mean[b * s..(b + 1) * s]
            .iter()
            .zip(&rstd[b * s..(b + 1) * s]);
        for ((o, &v), (&m, &r)) in row.iter_mut().zip(&xd[p * s..(p + 1) * s]).zip(stats) {
            *o = normalized(v, m, r, bias.is_some()) * w + beta;
        }
    });
    out
}

/// Gradients of [`channel_normalize`]: `(∂x, ∂γ, ∂β)`. With `u = g·γ` and sums over channels,
/// `∂x = ρ·(u - Σu/C - x̃·Σ(u·x̂)/C)` with bias and `∂x = ρ·(u - x̃·Σ(u·x̂)/C)` bias-free, where
/// `x̃ = (x - μ)·ρ` in both (the variance is centred in both); `∂γ = Σ g·x̂`, `∂β = Σ g` over `(b, s)`.
pub fn channel_normalize_backward<T: Float>(
    g: &Tensor<T>,
    x: &Tensor<T>,
    dims: NormDims,
    mean: &[T],
    rstd: &[T],
    weight: &[T],
    centred: bool,
) -> (Tensor<T>, Vec<T>, Vec<T>) {
    let (s, c, xd, gd) = (dims.spatial, dims.channels, x.data(), g.data());
    let n = T::from_usize(c).expect("channel count fits the float type");
    let plane = |p: usize, r: Range<usize>| (&xd[p * s..][r.clone()], &gd[p * s..][r]);
    let sum_u = over_channels(dims, |b, ch, r, acc: &mut [T]| {
        let (_, gs) = plane(b * c + ch, r);
        acc.iter_mut()
            .zip(gs)
            .for_each(|(a, &gv)| *a += gv * weight[ch]);
    });
    let sum_ux = over_channels(dims, |b, ch, r, acc: &mut [T]| {
        let stats = mean[b * s..][r.clone()]
            .iter()
            .zip(&rstd[b * s..][r.clone()]);
        let (xs, gs) = plane(b * c + ch, r);
        for (((a, &xv), &gv), (&m, &rs)) in acc.iter_mut().zip(xs).zip(gs).zip(stats) {
            *a += gv * weight[ch] * normalized(xv, m, rs, centred);
        }
    });
    let mut gx = Tensor::zeros(x.shape());
    for_each_row(gx.data_mut(), s, |p, row| {
        let (b, w) = (p / c, weight[p % c]);
        let (xs, gs) = plane(p, 0..s);
        let pixel = b * s..(b + 1) * s;
        let stats = mean[pixel.clone()].iter().zip(&rstd[pixel.clone()]);
        let sums = sum_u[pixel.clone()].iter().zip(&sum_ux[pixel]);
        for ((o, (&xv, &gv)), ((&m, &rs), (&su, &sux))) in
            row.iter_mut().zip(xs.iter().zip(gs)).zip(stats.zip(sums))
        {
            let shift = if centred { su / n } else { T::zero() };
            *o = rs * (gv * w - shift - (xv - m) * rs * (sux / n));
        }
    });
    let planes = dims.batch * c;
    let per_plane = |f: &(dyn Fn(T, T, T, T) -> T + Sync)| {
        let sums = plane_sums(planes, s, |p, r| {
            let b = p / c;
            let (xs, gs) = plane(p, r.clone());
            let stats = mean[b * s..][r.clone()].iter().zip(&rstd[b * s..][r]);
            xs.iter()
                .zip(gs)
                .zip(stats)
                .fold(0.0, |a, ((&xv, &gv), (&m, &rs))| {
                    a + f(xv, gv, m, rs).to_f64_exact()
                })
        });
        let totals: Vec<f64> = sum_over_batch(&sums, c);
        totals
            .into_iter()
            .map(T::from_f64_lossy)
            .collect::<Vec<T>>()
    };
    let weight_grad = per_plane(&|xv, gv, m, rs| gv * normalized(xv, m, rs, centred));
    let bias_grad = per_plane(&|_, gv, _, _| gv);
    (gx, weight_grad, bias_grad)
}
