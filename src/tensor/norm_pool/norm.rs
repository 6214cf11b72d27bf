//! BatchNorm and InstanceNorm kernels: statistics over groups of `(b, c)` planes of `x [B, C, S]`,
//! the normalisation `y = (x - μ_g)·ρ_g·w_c + β_c` with `ρ = 1/sqrt(σ² + eps)`, and its backward
//! (spec §1.2, §3.1–§3.2, §18.4).

use super::{batch_channel_rest, plane_sums, sum_over_batch};
use crate::tensor::parallel::for_each_row;
use crate::tensor::parallel::sequential_sum;
use crate::tensor::{lit, Float, Tensor};

/// `eps` of every BatchNorm and InstanceNorm of the network (PyTorch's default; spec §1.2, §5).
pub const EPS: f64 = 1e-5;

/// Momentum of the running-statistics update of BatchNorm (PyTorch's default; spec §1.2).
pub const MOMENTUM: f64 = 0.1;

/// Which `(b, c)` planes share one mean and variance.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Groups {
    /// One group per channel over all samples: BatchNorm.
    Channels,
    /// One group per `(b, c)` plane: InstanceNorm.
    Planes,
}

/// Sizes of an input viewed as `[B, C, S]`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct NormDims {
    /// `B`.
    pub batch: usize,
    /// `C`.
    pub channels: usize,
    /// `S`, the product of the axes after the channel axis.
    pub spatial: usize,
}

impl NormDims {
    /// The sizes of a shape `[B, C, ...]`; panics with `op` and the shape otherwise.
    pub fn of(op: &str, shape: &[usize]) -> Self {
        let (batch, channels, spatial) = batch_channel_rest(op, shape);
        Self {
            batch,
            channels,
            spatial,
        }
    }

    /// Group of plane `p = b·C + c`.
    fn group(&self, groups: Groups, plane: usize) -> usize {
        match groups {
            Groups::Channels => plane % self.channels,
            Groups::Planes => plane,
        }
    }

    /// Elements per group.
    pub fn count(&self, groups: Groups) -> usize {
        match groups {
            Groups::Channels => self.batch * self.spatial,
            Groups::Planes => self.spatial,
        }
    }

    /// Adds per-plane values `[B·C]` up to per-group values.
    fn combine<T: Float>(&self, groups: Groups, per_plane: Vec<T>) -> Vec<T> {
        match groups {
            Groups::Channels => sum_over_batch(&per_plane, self.channels),
            Groups::Planes => per_plane,
        }
    }
}

/// The running statistics of one BatchNorm: PyTorch's buffers `running_mean` and `running_var`,
/// each `[C]`. They are state, not parameters: training-mode BatchNorm updates them in place
/// ([`RunningStats::update`]) and evaluation-mode BatchNorm normalises with them.
#[derive(Clone, Debug, PartialEq)]
pub struct RunningStats<T: Float> {
    /// `running_mean [C]`.
    pub mean: Tensor<T>,
    /// `running_var [C]` (unbiased estimates).
    pub var: Tensor<T>,
}

impl<T: Float> RunningStats<T> {
    /// The statistics of a fresh PyTorch BatchNorm: mean 0, variance 1.
    pub fn new(channels: usize) -> Self {
        Self {
            mean: Tensor::zeros(&[channels]),
            var: Tensor::ones(&[channels]),
        }
    }

    /// Number of channels.
    pub fn channels(&self) -> usize {
        self.mean.len()
    }

    /// PyTorch's update with momentum `m` = [`MOMENTUM`]: `mean ← m·μ + (1 - m)·mean` and
    /// `var ← m·σ²_unbiased + (1 - m)·var`, where `σ²_unbiased = Σ(x - μ)² / (n - 1)`.
    pub fn update(&mut self, moments: &Moments<T>) {
        let m: T = lit(MOMENTUM);
        let keep = T::one() - m;
        let n1 = T::from_usize(moments.count - 1).expect("count fits the float type");
        let (mean, var) = (self.mean.data_mut(), self.var.data_mut());
        for c in 0..mean.len() {
            mean[c] = m * moments.mean[c] + keep * mean[c];
            var[c] = m * (moments.sq_dev[c] / n1) + keep * var[c];
        }
    }

    /// `(μ, ρ)` for evaluation mode: the running mean and `1/sqrt(running_var + eps)`.
    pub fn mean_rstd(&self) -> (Vec<T>, Vec<T>) {
        let eps: T = lit(EPS);
        let rstd = self.var.data().iter().map(|&v| (v + eps).sqrt().recip());
        (self.mean.data().to_vec(), rstd.collect())
    }
}

/// Batch statistics per group: mean, sum of squared deviations, and the elements per group.
#[derive(Clone, Debug)]
pub struct Moments<T> {
    /// `μ` per group.
    pub mean: Vec<T>,
    /// `Σ (x - μ)²` per group.
    pub sq_dev: Vec<T>,
    /// Elements per group `n`.
    pub count: usize,
}

impl<T: Float> Moments<T> {
    /// `ρ = 1/sqrt(σ² + eps)` with the biased variance `σ² = Σ(x - μ)² / n` (what BatchNorm and
    /// InstanceNorm normalise with).
    pub fn rstd(&self) -> Vec<T> {
        let (n, eps) = (
            T::from_usize(self.count).expect("count fits"),
            lit::<T>(EPS),
        );
        self.sq_dev
            .iter()
            .map(|&s| (s / n + eps).sqrt().recip())
            .collect()
    }
}

/// Mean and squared deviations of every group, in two passes (mean first, then `Σ (x - μ)²`).
pub fn moments<T: Float>(x: &Tensor<T>, dims: NormDims, groups: Groups) -> Moments<T> {
    let (s, data) = (dims.spatial, x.data());
    let count = dims.count(groups);
    let planes = dims.batch * dims.channels;
    let sums = plane_sums(planes, s, |p, r| sequential_sum(&data[p * s..][r]));
    let mean: Vec<f64> = dims
        .combine(groups, sums)
        .into_iter()
        .map(|v| v / count as f64)
        .collect();
    let squares = plane_sums(planes, s, |p, r| {
        let m = mean[dims.group(groups, p)];
        let xs = &data[p * s..][r];
        xs.iter().fold(0.0, |a, &v| {
            let d = v.to_f64_exact() - m;
            a + d * d
        })
    });
    Moments {
        sq_dev: to_float(dims.combine(groups, squares)),
        mean: to_float(mean),
        count,
    }
}

/// `f64` statistics rounded to the element type.
fn to_float<T: Float>(values: Vec<f64>) -> Vec<T> {
    values.into_iter().map(T::from_f64_lossy).collect()
}

/// `y = (x - μ_g)·ρ_g·w_c + β_c` for every element of plane `(b, c)` in group `g`; `w` = 1 and
/// `β` = 0 when absent.
pub fn normalize<T: Float>(
    x: &Tensor<T>,
    dims: NormDims,
    groups: Groups,
    mean: &[T],
    rstd: &[T],
    weight: Option<&[T]>,
    bias: Option<&[T]>,
) -> Tensor<T> {
    let (s, data) = (dims.spatial, x.data());
    let mut out = Tensor::zeros(x.shape());
    for_each_row(out.data_mut(), s, |p, row| {
        let (g, c) = (dims.group(groups, p), p % dims.channels);
        let w = weight.map_or(T::one(), |w| w[c]);
        let b = bias.map_or(T::zero(), |b| b[c]);
        let (m, r) = (mean[g], rstd[g]);
        for (o, &v) in row.iter_mut().zip(&data[p * s..(p + 1) * s]) {
            *o = (v - m) * r * w + b;
        }
    });
    out
}

/// Gradients of [`normalize`] for an upstream `g`.
pub struct NormGrads<T> {
    /// `∂/∂x`, shaped like `x`.
    pub x: Tensor<T>,
    /// `Σ g·x̂` per channel, `x̂ = (x - μ)·ρ` (the weight's gradient).
    pub weight: Vec<T>,
    /// `Σ g` per channel (the bias's gradient).
    pub bias: Vec<T>,
}

/// Backward of [`normalize`]. With `batch_stats` (training BatchNorm, InstanceNorm) μ and σ² are
/// functions of `x`, and with `n` elements per group
/// `∂x = w·ρ·(g - Σg/n - x̂·Σ(g·x̂)/n)` (sums over the group); without (evaluation BatchNorm) the
/// op is affine and `∂x = w·ρ·g`.
#[allow(clippy::too_many_arguments)]
pub fn normalize_backward<T: Float>(
    g: &Tensor<T>,
    x: &Tensor<T>,
    dims: NormDims,
    groups: Groups,
    mean: &[T],
    rstd: &[T],
    weight: Option<&[T]>,
    batch_stats: bool,
) -> NormGrads<T> {
    let (s, xd, gd) = (dims.spatial, x.data(), g.data());
    let planes = dims.batch * dims.channels;
    let sum_g = plane_sums(planes, s, |p, r| sequential_sum(&gd[p * s..][r]));
    let sum_gx = plane_sums(planes, s, |p, r| {
        let gi = dims.group(groups, p);
        let (m, rs) = (mean[gi], rstd[gi]);
        let (gs, xs) = (&gd[p * s..][r.clone()], &xd[p * s..][r]);
        gs.iter().zip(xs).fold(0.0, |a, (&gv, &xv)| {
            a + (gv * ((xv - m) * rs)).to_f64_exact()
        })
    });
    let bias_grad = to_float(sum_over_batch(&sum_g, dims.channels));
    let weight_grad = to_float(sum_over_batch(&sum_gx, dims.channels));
    let n = dims.count(groups) as f64;
    let means = |sums: Vec<f64>| -> Vec<T> {
        dims.combine(groups, sums)
            .into_iter()
            .map(|v| T::from_f64_lossy(v / n))
            .collect()
    };
    let (mean_g, mean_gx) = (means(sum_g), means(sum_gx));
    let mut gx = Tensor::zeros(x.shape());
    for_each_row(gx.data_mut(), s, |p, row| {
        let (gi, c) = (dims.group(groups, p), p % dims.channels);
        let (m, rs) = (mean[gi], rstd[gi]);
        let k = weight.map_or(T::one(), |w| w[c]) * rs;
        let (xs, gs) = (&xd[p * s..(p + 1) * s], &gd[p * s..(p + 1) * s]);
        if batch_stats {
            let (mg, mgx) = (mean_g[gi], mean_gx[gi]);
            for ((o, &xv), &gv) in row.iter_mut().zip(xs).zip(gs) {
                *o = k * (gv - mg - (xv - m) * rs * mgx);
            }
        } else {
            row.iter_mut().zip(gs).for_each(|(o, &gv)| *o = k * gv);
        }
    });
    NormGrads {
        x: gx,
        weight: weight_grad,
        bias: bias_grad,
    }
}
