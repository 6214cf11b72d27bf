//! Comparison of an op case with the PyTorch fixture of the same name.
//!
//! A fixture `tests/fixtures/ops/<case>.safetensors` (written by `tests/reference/make_fixtures.py`)
//! holds, per dtype `f32` and `f64`: the inputs `x0, x1, …`, torch's output `out`, a random upstream
//! gradient `grad_out` and torch's input gradients `grad_x0, …`. We run the case on the same inputs,
//! backpropagate the same `grad_out`, and report the largest differences relative to the largest
//! magnitude of torch's tensor.

use super::cases::OpCase;
use crate::autograd::{Tape, Var};
use crate::tensor::io::SafetensorsFile;
use crate::tensor::{Float, Tensor, TensorError};
use std::path::Path;

/// Accepted errors for one dtype: `(forward, gradients)`. In `f32` the two implementations round
/// differently (summation order, `exp`/`erf` implementations), so agreement is to a few ulps of the
/// largest value; gradients pass through more operations. In `f64` both are near-exact.
pub fn tolerances<T: Float>() -> (f64, f64) {
    match T::NAME {
        "f32" => (1e-5, 1e-4),
        _ => (1e-10, 1e-10),
    }
}

/// Errors of one case in one dtype.
#[derive(Clone, Debug)]
pub struct FixtureResult {
    /// Relative error of the output against the fixture's `out` (see [`relative_error`]).
    pub forward_error: f64,
    /// Largest relative error over the gradients (of every input and, for a layer, every
    /// parameter).
    pub grad_error: f64,
    /// The PyTorch version that wrote the fixture.
    pub torch_version: String,
}

/// `max|ours - reference| / max|reference|` (the plain maximum difference if the reference is 0).
pub fn relative_error<T: Float>(ours: &Tensor<T>, reference: &Tensor<T>) -> f64 {
    if ours.shape() != reference.shape() {
        return f64::INFINITY;
    }
    let diff = ours
        .data()
        .iter()
        .zip(reference.data())
        .fold(0.0_f64, |m, (&a, &b)| {
            m.max((a.to_f64_exact() - b.to_f64_exact()).abs())
        });
    let scale = reference.max_abs().to_f64_exact();
    if scale > 0.0 {
        diff / scale
    } else {
        diff
    }
}

/// Runs `case` on the inputs of its fixture in `dir/ops/` and compares output and gradients.
pub fn compare_fixture<T: Float>(
    case: &OpCase<T>,
    dir: &Path,
) -> Result<FixtureResult, TensorError> {
    let file = SafetensorsFile::open(dir.join("ops").join(format!("{}.safetensors", case.name)))?;
    let key = |name: &str| format!("{}.{name}", T::NAME);
    let inputs = (0..case.inputs.len())
        .map(|i| file.tensor::<T>(&key(&format!("x{i}"))))
        .collect::<Result<Vec<_>, _>>()?;
    let tape = Tape::new();
    let leaves: Vec<Var<T>> = inputs.into_iter().map(|x| tape.leaf(x)).collect();
    let out = (case.build)(&leaves);
    let forward_error = relative_error(out.value(), &file.tensor(&key("out"))?);
    let grads = out.backward_with(file.tensor(&key("grad_out"))?);
    let mut grad_error = 0.0_f64;
    for (i, leaf) in leaves.iter().enumerate() {
        let expected = file.tensor::<T>(&key(&format!("grad_x{i}")))?;
        let zeros = Tensor::zeros(leaf.shape());
        grad_error = grad_error.max(relative_error(grads.get(leaf).unwrap_or(&zeros), &expected));
    }
    let torch_version = torch_version(&file, case.name)?;
    Ok(FixtureResult {
        forward_error,
        grad_error,
        torch_version,
    })
}

/// The `torch_version` a fixture records; an error naming the fixture if it has none.
pub fn torch_version(file: &SafetensorsFile, fixture: &str) -> Result<String, TensorError> {
    match file.metadata()?.get("torch_version") {
        Some(v) if !v.is_empty() => Ok(v.clone()),
        _ => Err(TensorError(format!(
            "fixture {fixture}: metadata lacks torch_version"
        ))),
    }
}
