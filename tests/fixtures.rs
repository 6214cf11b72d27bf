//! Every registered op case against the PyTorch fixture of the same name (see
//! `tests/reference/make_fixtures.py`), in f32 and f64, on torch's inputs and upstream gradient.
//! Tolerances (`check::fixtures::tolerances`): f32 forward 1e-5 and gradients 1e-4 relative to the
//! largest magnitude; f64 1e-10.

mod common;

use dmio::check::default_fixture_dir;
use dmio::check::fixtures::{compare_fixture, tolerances};
use dmio::tensor::Float;

fn compare<T: Float>(name: &str) {
    let result = compare_fixture(&common::case::<T>(name), &default_fixture_dir())
        .unwrap_or_else(|e| panic!("{name} ({}): {e}", T::NAME));
    let (fwd_tol, grad_tol) = tolerances::<T>();
    assert!(
        result.forward_error <= fwd_tol && result.grad_error <= grad_tol,
        "{name} ({}) vs torch {}: forward error {:.3e} (tol {fwd_tol:e}), gradient error {:.3e} (tol {grad_tol:e})",
        T::NAME,
        result.torch_version,
        result.forward_error,
        result.grad_error
    );
}

fn check(name: &str) {
    compare::<f32>(name);
    compare::<f64>(name);
}

all_case_names!(per_case_tests; check);
