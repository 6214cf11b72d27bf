//! The verification harness itself must be able to fail.

use crate::common;

use dmio::autograd::Var;
use dmio::check::cases::{all_cases, Domain, Input, OpCase};
use dmio::check::default_fixture_dir;
use dmio::check::fixtures::{compare_fixture, relative_error};
use dmio::check::gradcheck::gradcheck;
use dmio::tensor::Tensor;

/// `x²` with the derivative `x` instead of `2x` must be caught.
#[test]
fn gradcheck_detects_a_wrong_derivative() {
    let wrong = OpCase::<f64> {
        name: "wrong_square",
        inputs: vec![Input {
            shape: vec![3, 2],
            domain: Domain::Positive,
        }],
        build: Box::new(|x: &[Var<f64>]| x[0].pointwise_from_input(|v| v * v, |v| v)),
    };
    let result = gradcheck(&wrong, 7);
    assert!(
        result.max_error > 0.1,
        "a derivative off by a factor of 2 gave error {:.3e}",
        result.max_error
    );
}

/// Running the `exp` fixture through `tanh` must show a large forward error.
#[test]
fn fixture_comparison_detects_a_wrong_op() {
    let mut impostor = common::case::<f32>("exp");
    impostor.build = Box::new(|x: &[Var<f32>]| x[0].tanh());
    let result = compare_fixture(&impostor, &default_fixture_dir()).expect("exp fixture");
    assert!(
        result.forward_error > 0.1,
        "tanh passed for exp with error {:.3e}",
        result.forward_error
    );
}

#[test]
fn a_missing_fixture_is_an_error_naming_the_file() {
    let mut case = common::case::<f64>("exp");
    case.name = "no_such_case";
    let err =
        compare_fixture(&case, &default_fixture_dir()).expect_err("missing fixture must fail");
    assert!(
        err.to_string().contains("no_such_case.safetensors"),
        "{err}"
    );
}

#[test]
fn relative_error_is_scaled_by_the_reference() {
    let reference = Tensor::<f64>::new(&[2], vec![10.0, -20.0]);
    let ours = Tensor::<f64>::new(&[2], vec![10.0, -19.0]);
    assert_eq!(relative_error(&ours, &reference), 0.05);
    assert_eq!(
        relative_error(&Tensor::zeros(&[3]), &reference),
        f64::INFINITY
    );
}

#[test]
fn case_names_are_unique() {
    let mut names: Vec<&str> = all_cases::<f64>().iter().map(|c| c.name).collect();
    names.sort_unstable();
    let before = names.len();
    names.dedup();
    assert_eq!(before, names.len(), "duplicate case names");
}
