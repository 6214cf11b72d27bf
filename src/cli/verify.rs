//! `dmio verify`: runs the inference a reference file describes and compares every intermediate
//! tensor it holds with ours (the file format is in [`crate::dmio::verify`] and the README).

use super::common::CliError;
use crate::dmio::model::Dmio;
use crate::dmio::verify::{verify, Reference, TensorDiff};
use crate::layers::Module;
use crate::tensor::Float;
use clap::Args;
use std::collections::BTreeMap;
use std::path::PathBuf;

/// Options of `dmio verify`.
#[derive(Args, Debug)]
pub struct VerifyArgs {
    /// The reference: config and iterations in the metadata, `model.*` weights, `input.left`,
    /// `input.right`, and any of the intermediates (`feat.x4` … `d0`, `lookup.k`, `disp.k`,
    /// `disp_full.k`, `final`).
    #[arg(long)]
    pub reference: PathBuf,
    /// Take the weights from this checkpoint instead of the reference's `model.*` tensors.
    #[arg(long)]
    pub weights: Option<PathBuf>,
    /// Compute in double precision.
    #[arg(long)]
    pub f64: bool,
    /// Largest accepted error relative to each tensor's largest magnitude.
    #[arg(long, default_value_t = 1e-4)]
    pub tol: f64,
}

/// Runs `dmio verify`; `Ok(false)` when some tensor is off by more than `--tol`.
pub fn run(args: &VerifyArgs) -> Result<bool, CliError> {
    let reference = Reference::read(&args.reference).map_err(|e| CliError::input(e.0))?;
    let weights = match &args.weights {
        Some(path) => {
            let net = Dmio::<f32>::load(path, Some(reference.config.clone()))
                .map_err(|e| CliError::input(e.0))?;
            Some(net.state_dict().into_iter().collect::<BTreeMap<_, _>>())
        }
        None => None,
    };
    let rows = match args.f64 {
        true => compare::<f64>(&reference, weights.as_ref(), args.tol),
        false => compare::<f32>(&reference, weights.as_ref(), args.tol),
    }?;
    print!("{}", table(&rows));
    let failed = rows.iter().filter(|r| r.first_difference.is_some()).count();
    let precision = if args.f64 { "f64" } else { "f32" };
    println!(
        "{} tensors compared in {precision} at tolerance {:e}: {failed} differ",
        rows.len(),
        args.tol
    );
    Ok(failed == 0)
}

fn compare<T: Float>(
    reference: &Reference,
    weights: Option<&BTreeMap<String, crate::tensor::Tensor<f32>>>,
    tol: f64,
) -> Result<Vec<TensorDiff>, CliError> {
    let net = reference
        .network::<T>(weights)
        .map_err(|e| CliError::input(format!("{}: {e}", "weights")))?;
    verify(reference, &net, tol).map_err(|e| CliError::input(e.0))
}

/// One row per tensor: name, shape, max abs and relative error, first differing index.
fn table(rows: &[TensorDiff]) -> String {
    let mut out = format!(
        "{:<14} {:<24} {:>11} {:>11}  first difference\n",
        "tensor", "shape", "max abs", "max rel"
    );
    for r in rows {
        let first = r
            .first_difference
            .as_ref()
            .map_or("-".to_string(), |i| format!("{i:?}"));
        out += &format!(
            "{:<14} {:<24} {:>11.3e} {:>11.3e}  {first}\n",
            r.name,
            format!("{:?}", r.shape),
            r.max_abs,
            r.max_rel
        );
    }
    out
}
