//! The registry of op cases that the gradient checks and the PyTorch fixtures both run.
//!
//! A case is a name, the shapes and value ranges of its inputs, and a function that builds the
//! computation from input [`Var`]s. `tests/reference/make_fixtures.py` builds the same computation
//! in torch under the same name; a case without a fixture fails the fixture test. Cases are grouped
//! in families, one file each; [`all_cases`] is their concatenation in a fixed order.

pub mod basic;
pub mod conv;
pub mod loss;
pub mod norm_pool;
pub mod sampling;

use crate::autograd::Var;
use crate::tensor::random::{uniform, SeededRng};
use crate::tensor::{lit, Float, Tensor};

/// Where an input's values are drawn from, so that the op is smooth around every sample.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Domain {
    /// Uniform in `[-2, 2)`.
    Any,
    /// Uniform in `[0.5, 2)` (log, sqrt, pow, division by this input).
    Positive,
    /// `|x|` in `[0.1, 2)` with either sign (kinks at 0: relu, abs, leaky_relu).
    AwayFromZero,
    /// Uniform in `[-2, 2)` but at least 0.05 from ±0.5, the bounds of the `clamp` cases.
    AwayFromHalf,
    /// Uniform in `[-30, 30)`: reaches the saturated and thresholded branches.
    Wide,
}

impl Domain {
    /// Samples a tensor of `shape` from this domain.
    pub fn sample<T: Float>(self, shape: &[usize], rng: &mut SeededRng) -> Tensor<T> {
        let raw = uniform::<f64>(shape, -2.0, 2.0, rng);
        let fix = |x: f64| -> f64 {
            match self {
                Domain::Any => x,
                Domain::Positive => 0.5 + (x + 2.0) * 0.375,
                Domain::AwayFromZero => (0.1 + x.abs() * 0.95).copysign(x),
                Domain::AwayFromHalf if (x.abs() - 0.5).abs() < 0.05 => x + 0.1_f64.copysign(x),
                Domain::AwayFromHalf => x,
                Domain::Wide => x * 15.0,
            }
        };
        Tensor::new(shape, raw.data().iter().map(|&x| lit(fix(x))).collect())
    }
}

/// One input of a case.
#[derive(Clone, Debug)]
pub struct Input {
    /// The input's shape.
    pub shape: Vec<usize>,
    /// Where its values are drawn from.
    pub domain: Domain,
}

/// Builds a case's output from its input values.
pub type BuildFn<T> = Box<dyn Fn(&[Var<T>]) -> Var<T>>;

/// A differentiable computation checked by finite differences and against PyTorch.
pub struct OpCase<T: Float> {
    /// Unique name; also the fixture file's stem.
    pub name: &'static str,
    /// The inputs, in the order `build` receives them (fixture keys `x0`, `x1`, …).
    pub inputs: Vec<Input>,
    /// Computes the output from the input variables.
    pub build: BuildFn<T>,
}

impl<T: Float> OpCase<T> {
    /// Samples every input from its domain.
    pub fn sample_inputs(&self, rng: &mut SeededRng) -> Vec<Tensor<T>> {
        self.inputs
            .iter()
            .map(|input| input.domain.sample(&input.shape, rng))
            .collect()
    }
}

pub(crate) fn input(domain: Domain, shape: &[usize]) -> Input {
    Input {
        shape: shape.to_vec(),
        domain,
    }
}

pub(crate) fn case<T: Float>(
    name: &'static str,
    inputs: Vec<Input>,
    build: impl Fn(&[Var<T>]) -> Var<T> + 'static,
) -> OpCase<T> {
    OpCase {
        name,
        inputs,
        build: Box::new(build),
    }
}

/// Every op case of every family, in a fixed order.
pub fn all_cases<T: Float>() -> Vec<OpCase<T>> {
    let families = [
        basic::cases(),
        conv::cases(),
        norm_pool::cases(),
        sampling::cases(),
        loss::cases(),
    ];
    families.into_iter().flatten().collect()
}
