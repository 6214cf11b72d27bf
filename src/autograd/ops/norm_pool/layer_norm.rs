//! Restormer's LayerNorm over the channel axis of an NCHW map (spec §10.2 step 1, §12.3;
//! Restormer `WithBias_LayerNorm` / `BiasFree_LayerNorm`), per pixel over the `C` channels with
//! the biased variance and eps 1e-5. Kernels and the backward formula:
//! [`crate::tensor::norm_pool::layer_norm`].

use crate::autograd::Var;
use crate::tensor::norm_pool::layer_norm::{
    channel_moments, channel_normalize, channel_normalize_backward,
};
use crate::tensor::norm_pool::norm::NormDims;
use crate::tensor::{Float, Tensor};

impl<T: Float> Var<T> {
    /// `WithBias_LayerNorm` on `[B, C, ...]`: `y = (x - μ)/sqrt(σ² + 1e-5)·γ + β` with `μ`, `σ²`
    /// (biased) over the channels of each pixel; `weight` = γ and `bias` = β are `[C]` (spec §10.2).
    pub fn channel_layer_norm(&self, weight: &Var<T>, bias: &Var<T>) -> Var<T> {
        layer_norm(self, weight, Some(bias))
    }

    /// `BiasFree_LayerNorm` on `[B, C, ...]`: `y = x/sqrt(σ² + 1e-5)·γ`, with `σ²` the biased
    /// variance over the channels of each pixel; `x` itself is **not** centred (Restormer).
    pub fn channel_layer_norm_bias_free(&self, weight: &Var<T>) -> Var<T> {
        layer_norm(self, weight, None)
    }
}

fn layer_norm<T: Float>(x: &Var<T>, weight: &Var<T>, bias: Option<&Var<T>>) -> Var<T> {
    let op = "channel_layer_norm";
    let dims = NormDims::of(op, x.shape());
    let c = dims.channels;
    for s in [Some(weight.shape()), bias.map(Var::shape)]
        .into_iter()
        .flatten()
    {
        if s != [c] {
            panic!(
                "{op}: input {:?} needs weight/bias of shape [{c}], got {s:?}",
                x.shape()
            );
        }
    }
    let (mean, rstd) = channel_moments(x.value(), dims);
    let w = weight.shared();
    let y = channel_normalize(
        x.value(),
        dims,
        &mean,
        &rstd,
        w.data(),
        bias.map(|b| b.value().data()),
    );
    let parents: Vec<&Var<T>> = [Some(x), Some(weight), bias]
        .into_iter()
        .flatten()
        .collect();
    let (saved_x, centred) = (x.shared(), bias.is_some());
    Var::from_op(y, &parents, move |g, need| {
        let (gx, gw, gb) =
            channel_normalize_backward(g, &saved_x, dims, &mean, &rstd, w.data(), centred);
        let mut out = vec![
            need[0].then_some(gx),
            need[1].then(|| Tensor::new(&[c], gw)),
        ];
        if centred {
            out.push(need[2].then(|| Tensor::new(&[c], gb)));
        }
        out
    })
}
