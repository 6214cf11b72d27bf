//! Checkpoints: parameters saved and loaded by their PyTorch `state_dict` names (spec §20.1).
//!
//! Loading is strict: every parameter must be in the file with its exact shape and element type,
//! and the file may hold nothing else except the keys PyTorch adds that carry no state we use
//! (`num_batches_tracked`). A `module.` prefix (IGEV trains under `DataParallel`) is stripped. All
//! problems are reported at once, naming each tensor, and nothing is assigned unless all checks
//! pass. BatchNorm running statistics (buffers) join when the module trait lists them.

use crate::autograd::Param;
use crate::tensor::io::{write_safetensors, SafetensorsFile};
use crate::tensor::{Float, Tensor, TensorError};
use std::collections::BTreeMap;
use std::path::Path;

/// Keys of a PyTorch state_dict that hold nothing to load (BatchNorm's step counter).
fn ignored(key: &str) -> bool {
    key.ends_with("num_batches_tracked")
}

/// Writes every parameter under its name, atomically and byte-for-byte deterministically.
pub fn save_params<T: Float>(
    path: impl AsRef<Path>,
    params: &[Param<T>],
    metadata: &BTreeMap<String, String>,
) -> Result<(), TensorError> {
    let values: Vec<_> = params
        .iter()
        .map(|p| (p.name().to_string(), Tensor::clone(&p.value())))
        .collect();
    let named: Vec<(&str, &Tensor<T>)> = values.iter().map(|(n, t)| (n.as_str(), t)).collect();
    write_safetensors(path, &named, metadata)
}

/// Loads every parameter of `params` from the safetensors file at `path`, strictly (see the
/// module documentation).
pub fn load_params_strict<T: Float>(
    path: impl AsRef<Path>,
    params: &[Param<T>],
) -> Result<(), TensorError> {
    let shown = path.as_ref().display().to_string();
    let file = SafetensorsFile::open(&path)?;
    let tensors = file.tensors()?;
    let stored: BTreeMap<&str, &str> = tensors
        .names()
        .into_iter()
        .map(|key| (key.strip_prefix("module.").unwrap_or(key), key.as_str()))
        .collect();
    let mut problems = Vec::new();
    let mut loaded = Vec::with_capacity(params.len());
    for param in params {
        let expected = param.value().shape().to_vec();
        match stored.get(param.name()) {
            None => problems.push(format!(
                "missing tensor {:?} (shape {expected:?})",
                param.name()
            )),
            Some(key) => match file.tensor::<T>(key) {
                Ok(t) if t.shape() == expected => loaded.push((param, t)),
                Ok(t) => problems.push(format!(
                    "tensor {:?} has shape {:?}, the model needs {expected:?}",
                    param.name(),
                    t.shape()
                )),
                Err(e) => problems.push(e.to_string()),
            },
        }
    }
    let wanted: std::collections::BTreeSet<&str> = params.iter().map(|p| p.name()).collect();
    for name in stored
        .keys()
        .filter(|n| !wanted.contains(*n) && !ignored(n))
    {
        problems.push(format!("unexpected tensor {name:?}"));
    }
    if !problems.is_empty() {
        return Err(TensorError(format!("{shown}: {}", problems.join("; "))));
    }
    loaded
        .into_iter()
        .for_each(|(param, value)| param.set_value(value));
    Ok(())
}
