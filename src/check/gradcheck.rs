//! Central finite differences in `f64` against the tape's backward.
//!
//! For a case with output `y(x₀, x₁, …)` and a fixed random upstream gradient `g`, the scalar
//! `f = Σ g ⊙ y` has `∂f/∂xᵢ` equal to what `y.backward_with(g)` returns for `xᵢ`. Each input element
//! is perturbed by `±h` and `(f(x + h) - f(x - h)) / 2h` is compared with it.
//!
//! Step and error model: with `h = 1e-6` the truncation error is `O(h²) ≈ 1e-12` and the rounding
//! error about `ε·|f| / h ≈ 1e-10·|f|`, so a correct backward agrees to ~1e-9; the tolerance
//! [`GRADCHECK_TOLERANCE`] = 1e-7 leaves two orders of margin and still catches any wrong rule.

use super::cases::OpCase;
use crate::autograd::{Tape, Var};
use crate::tensor::random::{normal, rng};
use crate::tensor::Tensor;

/// Finite-difference step.
pub const STEP: f64 = 1e-6;

/// Largest accepted [`GradcheckResult::max_error`].
pub const GRADCHECK_TOLERANCE: f64 = 1e-7;

/// The outcome of checking one case.
#[derive(Clone, Debug)]
pub struct GradcheckResult {
    /// max over inputs of `max|analytic - numeric| / max(1, max|numeric|)`.
    pub max_error: f64,
    /// Number of input elements perturbed.
    pub elements: usize,
}

/// The scalar `Σ g ⊙ build(inputs)`, computed without recording anything.
fn probe(case: &OpCase<f64>, inputs: &[Tensor<f64>], upstream: &Tensor<f64>) -> f64 {
    let vars: Vec<Var<f64>> = inputs.iter().cloned().map(Var::constant).collect();
    let out = (case.build)(&vars);
    out.value()
        .data()
        .iter()
        .zip(upstream.data())
        .map(|(y, g)| y * g)
        .sum()
}

/// Compares the analytic gradient of every input with central differences, on inputs drawn from
/// the case's domains with `seed`.
pub fn gradcheck(case: &OpCase<f64>, seed: u64) -> GradcheckResult {
    let mut rng = rng(seed);
    let inputs = case.sample_inputs(&mut rng);
    let tape = Tape::new();
    let leaves: Vec<Var<f64>> = inputs.iter().cloned().map(|x| tape.leaf(x)).collect();
    let out = (case.build)(&leaves);
    let upstream = normal::<f64>(out.shape(), &mut rng);
    let grads = out.backward_with(upstream.clone());

    let mut result = GradcheckResult {
        max_error: 0.0,
        elements: 0,
    };
    for (i, leaf) in leaves.iter().enumerate() {
        let zeros = Tensor::zeros(leaf.shape());
        let analytic = grads.get(leaf).unwrap_or(&zeros);
        let numeric = central_differences(&inputs[i], |v| {
            let mut perturbed = inputs.clone();
            perturbed[i] = v.clone();
            probe(case, &perturbed, &upstream)
        });
        result.max_error = result.max_error.max(scaled_error(analytic, &numeric));
        result.elements += numeric.len();
    }
    result
}

/// `max|analytic − numeric| / max(1, max|numeric|)`, the error model above.
pub(crate) fn scaled_error(analytic: &Tensor<f64>, numeric: &Tensor<f64>) -> f64 {
    let diff = analytic
        .data()
        .iter()
        .zip(numeric.data())
        .fold(0.0_f64, |m, (a, n)| m.max((a - n).abs()));
    diff / numeric.max_abs().max(1.0)
}

/// Central differences of `probe_at(v)` (a scalar computed with one tensor replaced by `v`) with
/// respect to every element of that tensor at `value`.
pub(crate) fn central_differences(
    value: &Tensor<f64>,
    mut probe_at: impl FnMut(&Tensor<f64>) -> f64,
) -> Tensor<f64> {
    let mut grad = Tensor::zeros(value.shape());
    let mut perturbed = value.clone();
    for j in 0..value.len() {
        let original = value.data()[j];
        perturbed.data_mut()[j] = original + STEP;
        let plus = probe_at(&perturbed);
        perturbed.data_mut()[j] = original - STEP;
        let minus = probe_at(&perturbed);
        perturbed.data_mut()[j] = original;
        grad.data_mut()[j] = (plus - minus) / (2.0 * STEP);
    }
    grad
}
