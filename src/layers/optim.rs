//! AdamW and gradient clipping, exactly as PyTorch computes them (spec §18.1).
//!
//! `torch.optim.AdamW` (single-tensor path, amsgrad off, no maximize), for step `t ≥ 1`:
//! ```text
//! θ ← θ·(1 − lr·λ)                       decoupled weight decay
//! m ← m + (1 − β₁)·(g − m)                torch's `lerp_`
//! v ← β₂·v + (1 − β₂)·g²
//! θ ← θ − (lr / (1 − β₁ᵗ)) · m / (√v / √(1 − β₂ᵗ) + ε)
//! ```

use crate::autograd::Param;
use crate::tensor::{Float, Tensor};

/// AdamW hyper-parameters; the defaults are IGEV's (spec §18.1).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdamWConfig {
    /// `(β₁, β₂)`, the decay rates of the moment estimates; default `(0.9, 0.999)`.
    pub betas: (f64, f64),
    /// `ε`, added to the denominator; default 1e-8.
    pub eps: f64,
    /// `λ`, the decoupled weight decay (multiplied by the learning rate); default 1e-5.
    pub weight_decay: f64,
}

impl Default for AdamWConfig {
    fn default() -> Self {
        Self {
            betas: (0.9, 0.999),
            eps: 1e-8,
            weight_decay: 1e-5,
        }
    }
}

/// One parameter's AdamW state (see [`AdamW::state`]).
#[derive(Clone, Debug)]
pub struct ParamState<T: Float> {
    /// The parameter's state_dict name, checked against the model's on [`AdamW::restore`].
    pub name: String,
    /// Steps this parameter has taken (PyTorch's per-parameter `step`).
    pub steps: u64,
    /// `(m, v)`: the first and second moment estimates.
    pub moments: Option<(Tensor<T>, Tensor<T>)>,
}

/// AdamW over a fixed list of parameters. Moments are kept per parameter, in list order.
pub struct AdamW<T: Float> {
    config: AdamWConfig,
    params: Vec<Param<T>>,
    moments: Vec<Option<(Tensor<T>, Tensor<T>)>>,
    steps: Vec<u64>,
}

impl<T: Float> AdamW<T> {
    /// An optimiser for `params` (their order fixes the order of all updates).
    pub fn new(params: Vec<Param<T>>, config: AdamWConfig) -> Self {
        let n = params.len();
        Self {
            config,
            params,
            moments: (0..n).map(|_| None).collect(),
            steps: vec![0; n],
        }
    }

    /// The parameters being optimised.
    pub fn params(&self) -> &[Param<T>] {
        &self.params
    }

    /// The optimiser state, per parameter in list order: its name, its step count and its first
    /// and second moments (`None` until it has had a gradient). With [`AdamW::restore`] this
    /// makes a run resumable bit for bit.
    pub fn state(&self) -> Vec<ParamState<T>> {
        self.params
            .iter()
            .zip(&self.moments)
            .zip(&self.steps)
            .map(|((p, m), &steps)| ParamState {
                name: p.name().to_string(),
                steps,
                moments: m.clone(),
            })
            .collect()
    }

    /// Restores a state saved by [`AdamW::state`]: the same parameters in the same order, with
    /// moments of their shapes. On any mismatch nothing is changed and the error names the
    /// parameter.
    pub fn restore(&mut self, state: Vec<ParamState<T>>) -> Result<(), String> {
        if state.len() != self.params.len() {
            return Err(format!(
                "optimiser state has {} parameters, the model {}",
                state.len(),
                self.params.len()
            ));
        }
        for (p, s) in self.params.iter().zip(&state) {
            let shape = p.value().shape().to_vec();
            let fits = s.moments.as_ref().is_none_or(|(m, v)| {
                m.shape() == shape.as_slice() && v.shape() == shape.as_slice()
            });
            if s.name != p.name() || !fits || (s.moments.is_none() != (s.steps == 0)) {
                return Err(format!(
                    "optimiser state for {} does not fit parameter {} {:?}",
                    s.name,
                    p.name(),
                    shape
                ));
            }
        }
        for (i, s) in state.into_iter().enumerate() {
            self.steps[i] = s.steps;
            self.moments[i] = s.moments;
        }
        Ok(())
    }

    /// One update with learning rate `lr`. Parameters without a gradient are skipped (their step
    /// count does not advance), as in PyTorch.
    pub fn step(&mut self, lr: f64) {
        let AdamWConfig {
            betas: (beta1, beta2),
            eps,
            weight_decay,
        } = self.config;
        for ((param, moments), steps) in self
            .params
            .iter()
            .zip(&mut self.moments)
            .zip(&mut self.steps)
        {
            let Some(grad) = param.grad() else { continue };
            *steps += 1;
            let t = *steps as i32;
            let (m, v) = moments
                .get_or_insert_with(|| (Tensor::zeros(grad.shape()), Tensor::zeros(grad.shape())));
            let step_size = T::from_f64_lossy(lr / (1.0 - beta1.powi(t)));
            let bias_correction2_sqrt = T::from_f64_lossy((1.0 - beta2.powi(t)).sqrt());
            let decay = T::from_f64_lossy(1.0 - lr * weight_decay);
            let (one_minus_b1, b2, one_minus_b2) = (
                T::from_f64_lossy(1.0 - beta1),
                T::from_f64_lossy(beta2),
                T::from_f64_lossy(1.0 - beta2),
            );
            let eps = T::from_f64_lossy(eps);
            let mut theta = Tensor::clone(&param.value());
            let it = theta
                .data_mut()
                .iter_mut()
                .zip(m.data_mut())
                .zip(v.data_mut())
                .zip(grad.data());
            for (((p, m), v), &g) in it {
                *p *= decay;
                *m += one_minus_b1 * (g - *m);
                *v = *v * b2 + one_minus_b2 * g * g;
                *p -= step_size * *m / (v.sqrt() / bias_correction2_sqrt + eps);
            }
            param.set_value(theta);
        }
    }
}

/// Scales all gradients so that their global L2 norm is at most `max_norm`
/// (`torch.nn.utils.clip_grad_norm_`: factor `min(1, max_norm / (norm + 1e-6))`, always applied).
/// Returns the norm before clipping. The norm is the L2 norm of the per-parameter norms, summed in
/// list order.
pub fn clip_grad_norm<T: Float>(params: &[Param<T>], max_norm: f64) -> f64 {
    let norms: Vec<f64> = params
        .iter()
        .filter_map(|p| p.grad())
        .map(|g| {
            crate::tensor::parallel::sum(&g.map(|v| v * v).into_data())
                .to_f64_exact()
                .sqrt()
        })
        .collect();
    let total = norms.iter().map(|n| n * n).sum::<f64>().sqrt();
    let coef = T::from_f64_lossy((max_norm / (total + 1e-6)).min(1.0));
    for p in params {
        p.map_grad(|g| g * coef);
    }
    total
}

/// Clamps every gradient element to `[-limit, limit]` (`torch.nn.utils.clip_grad_value_`).
pub fn clip_grad_value<T: Float>(params: &[Param<T>], limit: f64) {
    let limit = T::from_f64_lossy(limit);
    for p in params {
        p.map_grad(|g| g.max(-limit).min(limit));
    }
}
