//! The two checks of a layer case: central finite differences in `f64` over its inputs **and**
//! its parameters, and the comparison with its PyTorch fixture (same weights, inputs and upstream
//! gradient; output, input gradients and every parameter's gradient compared).

use super::fixtures::{relative_error, torch_version, FixtureResult};
use super::gradcheck::{central_differences as numeric, scaled_error, GradcheckResult};
use super::layer_cases::{randomize, Built, LayerCase};
use crate::autograd::{zero_grad, Param, Tape, Var};
use crate::layers::checkpoint::load_state_dict;
use crate::layers::module::Init;
use crate::tensor::io::SafetensorsFile;
use crate::tensor::random::{normal, rng};
use crate::tensor::{Float, Tensor, TensorError};
use std::collections::BTreeMap;
use std::path::Path;

/// The scalar `Σ g ⊙ forward(inputs)` at the parameters' current values, recording nothing.
fn probe(built: &Built<f64>, inputs: &[Tensor<f64>], upstream: &Tensor<f64>) -> f64 {
    let tape = Tape::inference();
    let vars: Vec<Var<f64>> = inputs.iter().map(|x| tape.leaf(x.clone())).collect();
    let out = (built.forward)(&tape, &vars);
    let y = out.value().data();
    y.iter().zip(upstream.data()).map(|(y, g)| y * g).sum()
}

/// Compares the tape's gradients of every input and every parameter of the case's module with
/// central differences, at parameters redrawn by [`randomize`] and inputs drawn with `seed`.
pub fn layer_gradcheck(case: &LayerCase<f64>, seed: u64) -> GradcheckResult {
    let built = (case.build)(&Init::new(seed));
    let mut r = rng(seed);
    randomize(&*built.module, &mut r);
    let inputs: Vec<Tensor<f64>> = case
        .inputs
        .iter()
        .map(|i| i.domain.sample(&i.shape, &mut r))
        .collect();
    let params = built.module.parameters();
    zero_grad(&params);
    let tape = Tape::new();
    let leaves: Vec<Var<f64>> = inputs.iter().map(|x| tape.leaf(x.clone())).collect();
    let out = (built.forward)(&tape, &leaves);
    let upstream = normal::<f64>(out.shape(), &mut r);
    let grads = out.backward_with(upstream.clone());

    let mut result = GradcheckResult {
        max_error: 0.0,
        elements: 0,
    };
    for (i, leaf) in leaves.iter().enumerate() {
        let zeros = Tensor::zeros(leaf.shape());
        let analytic = grads.get(leaf).unwrap_or(&zeros).clone();
        let num = numeric(&inputs[i], |v| {
            let mut current = inputs.clone();
            current[i] = v.clone();
            probe(&built, &current, &upstream)
        });
        result.max_error = result.max_error.max(scaled_error(&analytic, &num));
        result.elements += num.len();
    }
    for p in &params {
        let analytic = p.grad().unwrap_or_else(|| Tensor::zeros(p.value().shape()));
        let value = Tensor::clone(&p.value());
        let num = numeric(&value, |v| {
            p.set_value(v.clone());
            probe(&built, &inputs, &upstream)
        });
        p.set_value(value);
        result.max_error = result.max_error.max(scaled_error(&analytic, &num));
        result.elements += num.len();
    }
    zero_grad(&params);
    result
}

/// The errors of one layer case against its fixture `dir/layers/<name>.safetensors`:
/// `forward_error` for the output, `grad_error` the largest over input and parameter gradients,
/// each relative to the reference's largest magnitude.
pub fn compare_layer_fixture<T: Float>(
    case: &LayerCase<T>,
    dir: &Path,
) -> Result<FixtureResult, TensorError> {
    let path = dir
        .join("layers")
        .join(format!("{}.safetensors", case.name));
    let file = SafetensorsFile::open(&path)?;
    let key = |name: &str| format!("{}.{name}", T::NAME);
    let built = (case.build)(&Init::new(0));
    let state_prefix = key("state.");
    let mut state = BTreeMap::new();
    for name in file.tensors()?.names() {
        if let Some(stripped) = name.strip_prefix(&state_prefix) {
            state.insert(stripped.to_string(), file.tensor::<T>(name)?);
        }
    }
    load_state_dict(&*built.module, &state)
        .map_err(|e| TensorError(format!("{}: {e}", path.display())))?;
    let params: Vec<Param<T>> = built.module.parameters();
    zero_grad(&params);

    let tape = Tape::new();
    let leaves = (0..case.inputs.len())
        .map(|i| {
            file.tensor::<T>(&key(&format!("x{i}")))
                .map(|x| tape.leaf(x))
        })
        .collect::<Result<Vec<_>, _>>()?;
    let out = (built.forward)(&tape, &leaves);
    let forward_error = relative_error(out.value(), &file.tensor(&key("out"))?);
    let grads = out.backward_with(file.tensor(&key("grad_out"))?);
    let mut grad_error = 0.0_f64;
    for (i, leaf) in leaves.iter().enumerate() {
        let expected = file.tensor::<T>(&key(&format!("grad_x{i}")))?;
        let zeros = Tensor::zeros(leaf.shape());
        grad_error = grad_error.max(relative_error(grads.get(leaf).unwrap_or(&zeros), &expected));
    }
    for p in &params {
        let expected = file.tensor::<T>(&key(&format!("grad.{}", p.name())))?;
        let ours = p.grad().unwrap_or_else(|| Tensor::zeros(p.value().shape()));
        grad_error = grad_error.max(relative_error(&ours, &expected));
    }
    zero_grad(&params);
    let torch_version = torch_version(&file, case.name)?;
    Ok(FixtureResult {
        forward_error,
        grad_error,
        torch_version,
    })
}
