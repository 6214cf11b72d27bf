//! Normalisation modules: BatchNorm (2-D and 3-D, with running statistics and a train/eval
//! switch) and Restormer's channel LayerNorm (spec §1.2, §3.1, §10.2, §18.4). InstanceNorm has no
//! parameters in IGEV (`affine=False`) and is called directly as [`Var::instance_norm2d`].

use super::module::{Buffer, Entry, Init, ModeSwitch, Module};
use crate::autograd::{Param, Tape, Var};
use crate::tensor::norm_pool::norm::RunningStats;
use crate::tensor::{Float, Tensor};

/// `nn.BatchNorm2d` / `nn.BatchNorm3d` (eps 1e-5, momentum 0.1, affine): parameters `weight`,
/// `bias` and buffers `running_mean`, `running_var`, in that state_dict order.
pub struct BatchNorm<T: Float> {
    /// The per-channel scale `γ`, `[C]`, init 1 (state_dict name `weight`).
    pub weight: Param<T>,
    /// The per-channel shift `β`, `[C]`, init 0 (state_dict name `bias`).
    pub bias: Param<T>,
    /// The running mean `[C]`, init 0, used in evaluation mode (state_dict name `running_mean`).
    pub running_mean: Buffer<T>,
    /// The running unbiased variance `[C]`, init 1, used in evaluation mode (`running_var`).
    pub running_var: Buffer<T>,
    /// The train/eval switch, with the number of spatial axes (2 or 3).
    pub mode: ModeSwitch,
}

impl<T: Float> BatchNorm<T> {
    /// A fresh BatchNorm over `channels` and `spatial_dims` (2 or 3) axes: weight 1, bias 0,
    /// running mean 0, running variance 1, training mode.
    pub fn new(init: &Init, channels: usize, spatial_dims: usize) -> Self {
        Self {
            weight: init.ones("weight", &[channels]),
            bias: init.zeros("bias", &[channels]),
            running_mean: init.buffer("running_mean", Tensor::zeros(&[channels])),
            running_var: init.buffer("running_var", Tensor::ones(&[channels])),
            mode: ModeSwitch::new(spatial_dims),
        }
    }

    /// `x [B, C, spatial…]` normalised per channel: with the batch statistics in training mode
    /// (and the running statistics updated), with the running statistics in evaluation mode.
    pub fn forward(&self, tape: &Tape<T>, x: &Var<T>) -> Var<T> {
        let (w, b) = (tape.param(&self.weight), tape.param(&self.bias));
        let mut stats = RunningStats {
            mean: self.running_mean.value().clone(),
            var: self.running_var.value().clone(),
        };
        if !self.mode.training() {
            return x.batch_norm_eval(Some(&w), Some(&b), &stats);
        }
        let y = x.batch_norm_train(Some(&w), Some(&b), &mut stats);
        self.running_mean.set_value(stats.mean);
        self.running_var.set_value(stats.var);
        y
    }
}

impl<T: Float> Module<T> for BatchNorm<T> {
    fn visit<'a>(&'a self, f: &mut dyn FnMut(Entry<'a, T>)) {
        self.weight.visit(f);
        self.bias.visit(f);
        self.running_mean.visit(f);
        self.running_var.visit(f);
        f(Entry::Mode(&self.mode));
    }
}

/// LayerNorm over the channel axis of `[B, C, …]` (Restormer's `LayerNorm(dim, 'WithBias')` /
/// `'BiasFree'`, whose parameters sit in a `body` scope; `nn.LayerNorm(C)` applied to pixels as
/// tokens): `weight` and, with bias, `bias`, both `[C]`.
pub struct ChannelLayerNorm<T: Float> {
    /// The per-channel scale `[C]`, init 1 (state_dict name `weight`).
    pub weight: Param<T>,
    /// The per-channel shift `[C]`, init 0 (state_dict name `bias`); `None` for `BiasFree`.
    pub bias: Option<Param<T>>,
}

impl<T: Float> ChannelLayerNorm<T> {
    /// With bias (Restormer `WithBias_LayerNorm`): weight 1, bias 0.
    pub fn new(init: &Init, channels: usize) -> Self {
        Self {
            weight: init.ones("weight", &[channels]),
            bias: Some(init.zeros("bias", &[channels])),
        }
    }

    /// Without bias (`BiasFree_LayerNorm`, which also does not centre `x`).
    pub fn bias_free(init: &Init, channels: usize) -> Self {
        Self {
            weight: init.ones("weight", &[channels]),
            bias: None,
        }
    }

    /// `x [B, C, …]` normalised over `C` at each position.
    pub fn forward(&self, tape: &Tape<T>, x: &Var<T>) -> Var<T> {
        let w = tape.param(&self.weight);
        match &self.bias {
            Some(b) => x.channel_layer_norm(&w, &tape.param(b)),
            None => x.channel_layer_norm_bias_free(&w),
        }
    }
}

impl<T: Float> Module<T> for ChannelLayerNorm<T> {
    fn visit<'a>(&'a self, f: &mut dyn FnMut(Entry<'a, T>)) {
        self.weight.visit(f);
        self.bias.visit(f);
    }
}
