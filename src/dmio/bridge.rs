//! The diffusion bridge between the initial and the true disparity (paper Eq. (7)–(11),
//! Algorithm 1; spec §15.2–§16, ambiguities A3, A5, A6).
//!
//! A bridge state interpolates from `D0` at `t = 0` to the ground truth at `t = 1` by a schedule
//! `β(t)` that falls from 1 to ~0. Bridge states are data for backpropagation (spec A22): they are
//! plain tensors here.

use crate::tensor::{lit, Float, Tensor};
use rand::Rng;

/// Smallest `β` of the sigmoid schedule (Algorithm 1's clip).
pub const BETA_MIN: f64 = 1e-9;

/// The noise schedule `β(t)`, `t ∈ [0, 1]` (spec §16).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Schedule {
    /// `β(t) = 1 − t` (Table 3 "1 − t"; with the linear bridge, rectified flow).
    Linear,
    /// Algorithm 1: `v_s = σ(start/τ)`, `v_e = σ(end/τ)`, `o = σ((t·(end − start) + start)/τ)`,
    /// `β(t) = clip((v_e − o)/(v_e − v_s), 1e-9, 1)`. The default is (−3, 3, 1.1) (spec A10).
    Sigmoid {
        /// `τ` times the sigmoid's argument at `t = 0` (default −3).
        start: f64,
        /// `τ` times the sigmoid's argument at `t = 1`, above `start` (default 3).
        end: f64,
        /// The temperature `τ`, positive (default 1.1).
        tau: f64,
    },
}

impl Default for Schedule {
    fn default() -> Self {
        Schedule::Sigmoid {
            start: -3.0,
            end: 3.0,
            tau: 1.1,
        }
    }
}

fn sigmoid(x: f64) -> f64 {
    1.0 / (1.0 + (-x).exp())
}

impl Schedule {
    /// `β(t)`: 1 at `t = 0` (the state is `D0`), ~0 at `t = 1` (the ground truth).
    pub fn beta(self, t: f64) -> f64 {
        match self {
            Schedule::Linear => 1.0 - t,
            Schedule::Sigmoid { start, end, tau } => {
                let v_start = sigmoid(start / tau);
                let v_end = sigmoid(end / tau);
                let o = sigmoid((t * (end - start) + start) / tau);
                ((v_end - o) / (v_end - v_start)).clamp(BETA_MIN, 1.0)
            }
        }
    }
}

/// How the bridge mixes its endpoints (spec §16.3, A3).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum BridgeForm {
    /// `D_t = (1 − β)·D_gt + β·D0`, a true linear interpolation (the default, ours).
    #[default]
    Linear,
    /// The paper's literal Eq. (9): `D_t = √(1 − β)·D_gt + √β·D0`.
    SquareRoot,
}

impl BridgeForm {
    /// The weights `(a, b)` of `D_t = a·D_gt + b·D0` for a given `β`.
    pub fn weights(self, beta: f64) -> (f64, f64) {
        match self {
            BridgeForm::Linear => (1.0 - beta, beta),
            BridgeForm::SquareRoot => ((1.0 - beta).sqrt(), beta.sqrt()),
        }
    }
}

/// Eq. (9): the bridge states `D_t` for `gt4`, `d0` `[B, 1, h, w]` at one time per sample
/// (`times.len() = B`), as data.
pub fn bridge_state<T: Float>(
    gt4: &Tensor<T>,
    d0: &Tensor<T>,
    times: &[f64],
    schedule: Schedule,
    form: BridgeForm,
) -> Tensor<T> {
    assert_eq!(gt4.shape(), d0.shape(), "bridge_state: endpoints differ");
    let batch = gt4.shape()[0];
    assert_eq!(times.len(), batch, "bridge_state: one time per sample");
    let per_sample = gt4.len() / batch.max(1);
    let weights: Vec<(T, T)> = times
        .iter()
        .map(|&t| {
            let (a, b) = form.weights(schedule.beta(t));
            (lit(a), lit(b))
        })
        .collect();
    let (g, d) = (gt4.data(), d0.data());
    Tensor::from_fn(gt4.shape(), |i| {
        let (a, b) = weights[i / per_sample];
        a * g[i] + b * d[i]
    })
}

/// Spec A5: training times `t_k = (k + u)/N`, `u ~ U[0, 1)` drawn independently per sample, for
/// iteration `k` of `n`.
pub fn training_times(k: usize, n: usize, batch: usize, rng: &mut impl Rng) -> Vec<f64> {
    (0..batch)
        .map(|_| (k as f64 + rng.gen::<f64>()) / n as f64)
        .collect()
}

/// Inference time of step `t̂` of `n`: `t̂/N` (spec §15.4).
pub fn inference_time(step: usize, n: usize) -> f64 {
    step as f64 / n as f64
}

/// The sequence-loss weights `w_i = γ'^{N−i}`, `i = 1..N`, with IGEV's normalised
/// `γ' = 0.9^{15/(N−1)}` (spec §17.3, A8); for `N = 1` the single weight is 1.
pub fn sequence_weights(n: usize) -> Vec<f64> {
    if n <= 1 {
        return vec![1.0; n];
    }
    let gamma = 0.9_f64.powf(15.0 / (n as f64 - 1.0));
    (1..=n).map(|i| gamma.powi((n - i) as i32)).collect()
}
