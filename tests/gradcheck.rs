//! Every registered op case against central finite differences in f64, on two seeds.
//! Tolerance: `GRADCHECK_TOLERANCE` = 1e-7 (error model in `check::gradcheck`).

mod common;

use dmio::autograd::Var;
use dmio::check::cases::{Domain, Input, OpCase};
use dmio::check::gradcheck::{gradcheck, GRADCHECK_TOLERANCE};

fn check(name: &str) {
    let case = common::case::<f64>(name);
    for seed in [1, 2] {
        let result = gradcheck(&case, seed);
        assert!(
            result.max_error <= GRADCHECK_TOLERANCE,
            "{name} (seed {seed}): gradient error {:.3e} over {} elements exceeds {GRADCHECK_TOLERANCE:e}",
            result.max_error,
            result.elements
        );
    }
}

all_case_names!(per_case_tests; check);

/// The harness must catch a wrong backward: `x²` with the derivative `x` instead of `2x`.
#[test]
fn gradcheck_detects_a_wrong_derivative() {
    let wrong = OpCase::<f64> {
        name: "wrong_square",
        inputs: vec![Input { shape: vec![3, 2], domain: Domain::Positive }],
        build: Box::new(|x: &[Var<f64>]| x[0].pointwise_from_input(|v| v * v, |v| v)),
    };
    let result = gradcheck(&wrong, 7);
    assert!(result.max_error > 0.1, "a derivative off by a factor of 2 gave error {:.3e}", result.max_error);
}
