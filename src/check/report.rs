//! `dmio selfcheck`: every op case's and every layer case's gradient check and fixture
//! comparisons, as one table.

use super::cases::all_cases;
use super::fixtures::{compare_fixture, tolerances, FixtureResult};
use super::gradcheck::{gradcheck, GRADCHECK_TOLERANCE};
use super::layer_cases::all_layer_cases;
use super::layer_check::{compare_layer_fixture, layer_gradcheck};
use crate::tensor::Float;
use std::path::Path;

/// Seed of the gradient checks run by `selfcheck`.
pub const SELFCHECK_SEED: u64 = 2024;

/// One row of the table.
#[derive(Clone, Debug)]
pub struct Row {
    /// The case's name (an op case's or a layer case's).
    pub op: &'static str,
    /// The gradient check's largest error (see `GradcheckResult::max_error`).
    pub gradcheck_error: f64,
    /// `(forward, gradient)` errors against torch in f32 and f64, or the reason they are missing.
    pub f32: Result<(f64, f64), String>,
    /// The same in f64.
    pub f64: Result<(f64, f64), String>,
}

impl Row {
    /// True if every error is within its tolerance and both fixtures were readable.
    pub fn ok(&self) -> bool {
        self.gradcheck_error <= GRADCHECK_TOLERANCE
            && within::<f32>(&self.f32)
            && within::<f64>(&self.f64)
    }
}

fn within<T: Float>(errors: &Result<(f64, f64), String>) -> bool {
    let (fwd_tol, grad_tol) = tolerances::<T>();
    matches!(errors, Ok((f, g)) if *f <= fwd_tol && *g <= grad_tol)
}

fn errors(result: Result<FixtureResult, crate::tensor::TensorError>) -> Result<(f64, f64), String> {
    result
        .map(|r| (r.forward_error, r.grad_error))
        .map_err(|e| e.to_string())
}

fn fixture_errors<T: Float>(index: usize, dir: &Path) -> Result<(f64, f64), String> {
    errors(compare_fixture(&all_cases::<T>()[index], dir))
}

fn layer_fixture_errors<T: Float>(index: usize, dir: &Path) -> Result<(f64, f64), String> {
    errors(compare_layer_fixture(&all_layer_cases::<T>()[index], dir))
}

/// Runs every op case and then every layer case: the f64 gradient check and the f32 and f64
/// fixture comparisons.
pub fn run(fixture_dir: &Path) -> Vec<Row> {
    let ops = all_cases::<f64>()
        .into_iter()
        .enumerate()
        .map(|(i, case)| Row {
            op: case.name,
            gradcheck_error: gradcheck(&case, SELFCHECK_SEED).max_error,
            f32: fixture_errors::<f32>(i, fixture_dir),
            f64: fixture_errors::<f64>(i, fixture_dir),
        });
    let layers = all_layer_cases::<f64>()
        .into_iter()
        .enumerate()
        .map(|(i, case)| Row {
            op: case.name,
            gradcheck_error: layer_gradcheck(&case, SELFCHECK_SEED).max_error,
            f32: layer_fixture_errors::<f32>(i, fixture_dir),
            f64: layer_fixture_errors::<f64>(i, fixture_dir),
        });
    ops.chain(layers).collect()
}

/// The table as text, one line per op or layer, with the tolerances in the header.
pub fn format_table(rows: &[Row]) -> String {
    let (f32_fwd, f32_grad) = tolerances::<f32>();
    let (f64_fwd, _) = tolerances::<f64>();
    let mut out = format!(
        "{:<32} {:>10} {:>10} {:>10} {:>10} {:>10}  ok\n{:<32} {:>10.0e} {:>10.0e} {:>10.0e} {:>10.0e} {:>10.0e}\n",
        "op / layer", "gradcheck", "f32 fwd", "f32 grad", "f64 fwd", "f64 grad", "tolerance", GRADCHECK_TOLERANCE,
        f32_fwd, f32_grad, f64_fwd, f64_fwd,
    );
    for row in rows {
        let cells = |r: &Result<(f64, f64), String>| match r {
            Ok((f, g)) => format!("{f:>10.2e} {g:>10.2e}"),
            Err(_) => format!("{:>10} {:>10}", "missing", "missing"),
        };
        let verdict = if row.ok() { "ok" } else { "FAIL" };
        out += &format!(
            "{:<32} {:>10.2e} {} {}  {verdict}\n",
            row.op,
            row.gradcheck_error,
            cells(&row.f32),
            cells(&row.f64)
        );
        for err in [&row.f32, &row.f64]
            .into_iter()
            .filter_map(|r| r.as_ref().err())
        {
            out += &format!("    {err}\n");
        }
    }
    out
}
