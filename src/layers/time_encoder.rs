//! The DMIO time encoder (spec §13, paper "Time Encoder"): a diffusion time `t ∈ [0, 1]` per
//! sample → a time embedding `t_e` that the T-GRU (spec §12.6) and the motion encoder (§12.2) add
//! to their features.
//!
//! `s = 1000·t` (the "linear embedding"), then the transformer's sinusoidal embedding of `s`
//! (fixed, no parameters), then `mlp.0` Linear(dim → hidden), exact GELU, `mlp.2`
//! Linear(hidden → dim) (PyTorch `nn.Sequential(Linear, GELU, Linear)` named `mlp`).

use super::conv::Linear;
use super::module::{Entry, Init, Module};
use crate::autograd::{Tape, Var};
use crate::tensor::{lit, Float, Tensor};

/// The factor of the linear embedding `s = SCALE · t`.
pub const SCALE: f64 = 1000.0;

/// The base of the sinusoid's geometric frequency ladder.
pub const MAX_PERIOD: f64 = 10000.0;

/// The sinusoidal embedding of `s = 1000·t` for each `t`, `[B, dim]`, with `half = dim/2` and
/// `ω_k = exp(−ln(10000)·k/(half − 1))`, `k = 0..half`:
/// `e = [sin(s ω_0), …, sin(s ω_{half−1}), cos(s ω_0), …, cos(s ω_{half−1})]` (all sines first).
///
/// Computed in `f64` and rounded once to `T`, so `f32` and `f64` models see the same embedding
/// up to that rounding (arguments reach `1000` rad, where an `f32` argument alone would be off by
/// ~`6e-5`). `dim` must be even and at least 4 (`half − 1 > 0`).
pub fn sinusoidal_embedding<T: Float>(t: &[f64], dim: usize) -> Tensor<T> {
    assert!(
        dim >= 4 && dim.is_multiple_of(2),
        "sinusoidal_embedding: dim {dim} must be even and at least 4"
    );
    let half = dim / 2;
    let step = -MAX_PERIOD.ln() / (half - 1) as f64;
    Tensor::from_fn(&[t.len(), dim], |i| {
        let (b, j) = (i / dim, i % dim);
        let s = SCALE * t[b];
        let omega = (step * (j % half) as f64).exp();
        let v = if j < half {
            (s * omega).sin()
        } else {
            (s * omega).cos()
        };
        lit(v)
    })
}

/// `update_block.time_encoder` (spec §13): `t_e = mlp.2(GELU(mlp.0(e(t))))`, with `e` the
/// [`sinusoidal_embedding`] of width `dim` (128 in the model) and an MLP hidden width `hidden`
/// (512 in the model).
pub struct TimeEncoder<T: Float> {
    /// `mlp.0`: Linear(dim → hidden).
    pub mlp0: Linear<T>,
    /// `mlp.2`: Linear(hidden → dim).
    pub mlp2: Linear<T>,
    dim: usize,
}

impl<T: Float> TimeEncoder<T> {
    /// A time encoder in `init`'s scope with PyTorch's default initialisation; with
    /// `zero_init_output`, `mlp.2`'s weight and bias start at zero so that `t_e = 0` (spec §18.5:
    /// DMIO's time conditioning starts out inactive).
    pub fn new(init: &Init, dim: usize, hidden: usize, zero_init_output: bool) -> Self {
        assert!(
            dim >= 4 && dim.is_multiple_of(2),
            "TimeEncoder: dim {dim} must be even and at least 4"
        );
        let mlp = init.sub("mlp");
        let mlp0 = Linear::new(&mlp.sub(0), dim, hidden);
        let mlp2 = match zero_init_output {
            true => Linear::zeros(&mlp.sub(2), hidden, dim),
            false => Linear::new(&mlp.sub(2), hidden, dim),
        };
        Self { mlp0, mlp2, dim }
    }

    /// Width of the embedding (and of `t_e`).
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// `t_e [B, dim]` for the times `t` of the `B` samples. `t` is data, not learnt: the
    /// sinusoid enters the tape as a constant and no gradient flows to it.
    pub fn forward(&self, tape: &Tape<T>, t: &[f64]) -> Var<T> {
        let e = Var::constant(sinusoidal_embedding(t, self.dim));
        let hidden = self.mlp0.forward(tape, &e).gelu();
        self.mlp2.forward(tape, &hidden)
    }
}

impl<T: Float> Module<T> for TimeEncoder<T> {
    fn visit<'a>(&'a self, f: &mut dyn FnMut(Entry<'a, T>)) {
        self.mlp0.visit(f);
        self.mlp2.visit(f);
    }
}
