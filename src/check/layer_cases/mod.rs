//! The registry of layer cases: modules checked by finite differences (inputs and parameters)
//! and against the same module in PyTorch with identical weights.
//!
//! A case is a name, the shapes and domains of its inputs, and a function that builds the module
//! in an [`Init`] scope and returns it with its forward pass. `tests/reference/make_layer_fixtures.py`
//! builds the same module in torch under the same name. Cases are grouped in families, one file
//! each; [`all_layer_cases`] is their concatenation in a fixed order.
//!
//! Parameters are not checked at their initial values (zeros and ones would hide mistakes): both
//! checks first redraw every parameter and buffer with [`randomize`] (the torch script applies
//! the same rule with its own generator and stores the values it used).

pub mod attention;
pub mod basic;
pub mod blocks;
pub mod recurrent;

use super::cases::Input;
use crate::autograd::{Tape, Var};
use crate::layers::module::{Entry, Init, Module};
use crate::tensor::random::{uniform, SeededRng};
use crate::tensor::{Float, Tensor};
use std::rc::Rc;

/// A forward pass over a case's inputs, recording on the given tape.
pub type ForwardFn<T> = Box<dyn Fn(&Tape<T>, &[Var<T>]) -> Var<T>>;

/// A built module and its forward pass over the case's inputs.
pub struct Built<T: Float> {
    /// The module, shared with the forward closure.
    pub module: Rc<dyn Module<T>>,
    /// The forward pass of `module` over the case's inputs.
    pub forward: ForwardFn<T>,
}

/// Wraps a module and a forward written against its concrete type.
pub fn built<T: Float, M: Module<T> + 'static>(
    module: M,
    forward: impl Fn(&M, &Tape<T>, &[Var<T>]) -> Var<T> + 'static,
) -> Built<T> {
    let module = Rc::new(module);
    let held = Rc::clone(&module);
    Built {
        module,
        forward: Box::new(move |tape, xs| forward(&held, tape, xs)),
    }
}

/// Builds a case's module in a scope (the root scope of the fixture's state_dict names).
pub type BuildLayerFn<T> = Box<dyn Fn(&Init) -> Built<T>>;

/// A module checked by finite differences and against PyTorch.
pub struct LayerCase<T: Float> {
    /// Unique name; also the fixture file's stem (`tests/fixtures/layers/<name>.safetensors`).
    pub name: &'static str,
    /// The inputs, in the order the forward receives them.
    pub inputs: Vec<Input>,
    /// Builds the module in the given scope.
    pub build: BuildLayerFn<T>,
}

pub(crate) fn layer_case<T: Float>(
    name: &'static str,
    inputs: Vec<Input>,
    build: impl Fn(&Init) -> Built<T> + 'static,
) -> LayerCase<T> {
    LayerCase {
        name,
        inputs,
        build: Box::new(build),
    }
}

/// Every layer case of every family, in a fixed order.
pub fn all_layer_cases<T: Float>() -> Vec<LayerCase<T>> {
    let families = [
        basic::cases(),
        blocks::cases(),
        recurrent::cases(),
        attention::cases(),
    ];
    families.into_iter().flatten().collect()
}

/// Redraws every parameter and buffer of `module` (the rule `tests/reference/layer_lib.py`
/// mirrors), in visit order:
/// - a tensor of 2 or more axes: uniform in `±1/√fan_in`, `fan_in = numel / shape[0]` (a conv
///   or linear weight at PyTorch's default scale);
/// - a `[C]` parameter named `…weight` (a norm's scale): uniform in `[0.5, 1.5)`;
/// - a buffer named `…running_var`: uniform in `[0.5, 1.5)`;
/// - any other 1-axis tensor (biases, running means): uniform in `[-0.5, 0.5)`.
pub fn randomize<T: Float>(module: &dyn Module<T>, rng: &mut SeededRng) {
    module.visit(&mut |entry| match entry {
        Entry::Param(p) => {
            let value = redraw(p.name(), p.value().shape(), rng);
            p.set_value(value)
        }
        Entry::Buffer(b) => {
            let value = redraw(b.name(), b.value().shape(), rng);
            b.set_value(value)
        }
        Entry::Mode(_) | Entry::Alias(..) => {}
    });
}

fn redraw<T: Float>(name: &str, shape: &[usize], rng: &mut SeededRng) -> Tensor<T> {
    let numel: usize = shape.iter().product();
    let (lo, hi) = if shape.len() >= 2 {
        let bound = 1.0 / ((numel / shape[0].max(1)).max(1) as f64).sqrt();
        (-bound, bound)
    } else if name.ends_with("weight") || name.ends_with("running_var") {
        (0.5, 1.5)
    } else {
        (-0.5, 0.5)
    };
    uniform::<f64>(shape, lo, hi, rng).cast()
}
