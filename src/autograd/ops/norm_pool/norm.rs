//! BatchNorm (training and evaluation form) and InstanceNorm on `[B, C, ...]` (spec §1.2, §3.1,
//! §3.2, §18.4).
//!
//! Forward `y = (x - μ)·ρ·w + β` per channel with `ρ = 1/sqrt(σ² + 1e-5)`. When `μ`, `σ²` are
//! statistics of the batch (training BatchNorm, InstanceNorm) the backward goes through them:
//! `∂x = w·ρ·(g - mean(g) - x̂·mean(g·x̂))` over each group; with running statistics (evaluation
//! BatchNorm) the op is affine per channel and `∂x = w·ρ·g`. Always `∂w = Σ g·x̂`, `∂β = Σ g`.

use crate::autograd::Var;
use crate::tensor::norm_pool::norm::{
    moments, normalize, normalize_backward, Groups, NormDims, RunningStats,
};
use crate::tensor::{Float, Tensor};

impl<T: Float> Var<T> {
    /// BatchNorm in training mode on `[B, C, ...]` (2-D maps, 3-D volumes): normalises with the
    /// batch mean and **biased** batch variance over all non-channel axes, eps 1e-5, optional
    /// affine `weight`, `bias` `[C]`; and updates `running` in place with momentum 0.1 from the
    /// **unbiased** batch variance, as PyTorch does (spec §1.2). The update happens even on an
    /// inference tape, like PyTorch's `train()` mode under `no_grad`.
    pub fn batch_norm_train(
        &self,
        weight: Option<&Var<T>>,
        bias: Option<&Var<T>>,
        running: &mut RunningStats<T>,
    ) -> Var<T> {
        let dims = NormDims::of("batch_norm_train", self.shape());
        check_channels(
            "batch_norm_train",
            self.shape(),
            weight,
            bias,
            Some(running),
        );
        if dims.count(Groups::Channels) < 2 {
            panic!(
                "batch_norm_train: need more than one value per channel, got shape {:?}",
                self.shape()
            );
        }
        let stats = moments(self.value(), dims, Groups::Channels);
        running.update(&stats);
        record(
            self,
            weight,
            bias,
            dims,
            Groups::Channels,
            stats.mean.clone(),
            stats.rstd(),
            true,
        )
    }

    /// BatchNorm in evaluation mode: `y = (x - running_mean)/sqrt(running_var + 1e-5)·w + β` per
    /// channel (spec §1.2); the gradient flows to `x`, `weight` and `bias`, not to the statistics.
    pub fn batch_norm_eval(
        &self,
        weight: Option<&Var<T>>,
        bias: Option<&Var<T>>,
        running: &RunningStats<T>,
    ) -> Var<T> {
        let dims = NormDims::of("batch_norm_eval", self.shape());
        check_channels("batch_norm_eval", self.shape(), weight, bias, Some(running));
        let (mean, rstd) = running.mean_rstd();
        record(
            self,
            weight,
            bias,
            dims,
            Groups::Channels,
            mean,
            rstd,
            false,
        )
    }

    /// InstanceNorm2d on `[B, C, H, W]`: per sample and channel over `H×W`, biased variance,
    /// eps 1e-5, no running statistics (spec §1.2, §3.2); optional affine `weight`, `bias` `[C]`.
    pub fn instance_norm2d(&self, weight: Option<&Var<T>>, bias: Option<&Var<T>>) -> Var<T> {
        if self.shape().len() != 4 {
            panic!(
                "instance_norm2d: expected [B, C, H, W], got shape {:?}",
                self.shape()
            );
        }
        let dims = NormDims::of("instance_norm2d", self.shape());
        check_channels("instance_norm2d", self.shape(), weight, bias, None);
        let stats = moments(self.value(), dims, Groups::Planes);
        record(
            self,
            weight,
            bias,
            dims,
            Groups::Planes,
            stats.mean.clone(),
            stats.rstd(),
            true,
        )
    }
}

/// Panics unless `weight`, `bias` and the running statistics are all `[C]` for input `shape`.
fn check_channels<T: Float>(
    op: &str,
    shape: &[usize],
    weight: Option<&Var<T>>,
    bias: Option<&Var<T>>,
    running: Option<&RunningStats<T>>,
) {
    let c = shape[1];
    let shapes = [weight.map(Var::shape), bias.map(Var::shape)];
    let stats = running.map(|r| [r.mean.shape(), r.var.shape()]);
    let all = shapes
        .into_iter()
        .flatten()
        .chain(stats.into_iter().flatten());
    for s in all {
        if s != [c] {
            panic!("{op}: input {shape:?} needs per-channel tensors of shape [{c}], got {s:?}");
        }
    }
}

/// Normalises `x` with the given per-group `(μ, ρ)` and records the backward.
#[allow(clippy::too_many_arguments)]
fn record<T: Float>(
    x: &Var<T>,
    weight: Option<&Var<T>>,
    bias: Option<&Var<T>>,
    dims: NormDims,
    groups: Groups,
    mean: Vec<T>,
    rstd: Vec<T>,
    batch_stats: bool,
) -> Var<T> {
    let w = weight.map(Var::shared);
    let b = bias.map(Var::shared);
    let y = normalize(
        x.value(),
        dims,
        groups,
        &mean,
        &rstd,
        w.as_ref().map(|w| w.data()),
        b.as_ref().map(|b| b.data()),
    );
    let parents: Vec<&Var<T>> = [Some(x), weight, bias].into_iter().flatten().collect();
    let (saved_x, has_bias) = (x.shared(), bias.is_some());
    Var::from_op(y, &parents, move |g, need| {
        let wd = w.as_ref().map(|w| w.data());
        let grads = normalize_backward(g, &saved_x, dims, groups, &mean, &rstd, wd, batch_stats);
        let per_channel = |v: Vec<T>| Tensor::new(&[dims.channels], v);
        let mut out = vec![need[0].then_some(grads.x)];
        if w.is_some() {
            out.push(need[out.len()].then(|| per_channel(grads.weight)));
        }
        if has_bias {
            out.push(need[out.len()].then(|| per_channel(grads.bias)));
        }
        out
    })
}
