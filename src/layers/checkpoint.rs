//! Checkpoints: a module's parameters and buffers saved and loaded by their PyTorch `state_dict`
//! names (spec §20.1).
//!
//! Loading is strict: every parameter and buffer must be in the file with its exact shape and
//! element type, and the file may hold nothing else except the keys PyTorch adds that carry no
//! state we use (`num_batches_tracked`). A `module.` prefix (IGEV trains under `DataParallel`) is
//! stripped. Aliases (a module registered under two names) are written under both names and
//! accepted, not required, when loading. All problems are reported at once, naming each tensor and both shapes, and nothing is
//! assigned unless all checks pass. Writes are atomic ([`write_safetensors`]).

use super::module::{Entry, Module};
use crate::tensor::io::{write_safetensors, SafetensorsFile};
use crate::tensor::{Float, Tensor, TensorError};
use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

/// Keys of a PyTorch state_dict that hold nothing to load (BatchNorm's step counter).
fn ignored(key: &str) -> bool {
    key.ends_with("num_batches_tracked")
}

/// Writes every parameter and buffer of `module` under its name, atomically and byte-for-byte
/// deterministically, with `metadata` in the header.
pub fn save_checkpoint<T: Float>(
    path: impl AsRef<Path>,
    module: &dyn Module<T>,
    metadata: &BTreeMap<String, String>,
) -> Result<(), TensorError> {
    let state = module.state_dict();
    let named: Vec<(&str, &Tensor<T>)> = state.iter().map(|(n, t)| (n.as_str(), t)).collect();
    write_safetensors(path, &named, metadata)
}

/// Loads every parameter and buffer of `module` from the safetensors file at `path`, strictly
/// (see the module documentation). Returns the file's metadata.
pub fn load_checkpoint<T: Float>(
    path: impl AsRef<Path>,
    module: &dyn Module<T>,
) -> Result<BTreeMap<String, String>, TensorError> {
    let shown = path.as_ref().display().to_string();
    let file = SafetensorsFile::open(&path)?;
    let tensors = file.tensors()?;
    let names = tensors.names();
    let mut source = BTreeMap::new();
    for key in names {
        let name = key.strip_prefix("module.").unwrap_or(key);
        source.insert(name.to_string(), key.to_string());
    }
    load_from(module, &source, |key| file.tensor::<T>(key))
        .map_err(|e| TensorError(format!("{shown}: {e}")))?;
    file.metadata()
}

/// Loads `module` strictly from a name → tensor map (a state_dict in memory).
pub fn load_state_dict<T: Float>(
    module: &dyn Module<T>,
    state: &BTreeMap<String, Tensor<T>>,
) -> Result<(), TensorError> {
    let source = state.keys().map(|k| (k.clone(), k.clone())).collect();
    load_from(module, &source, |key| Ok(state[key].clone()))
}

/// The strict load: `source` maps each state_dict name to the key `read` takes.
fn load_from<T: Float>(
    module: &dyn Module<T>,
    source: &BTreeMap<String, String>,
    read: impl Fn(&str) -> Result<Tensor<T>, TensorError>,
) -> Result<(), TensorError> {
    let mut problems = Vec::new();
    let mut loaded: Vec<(String, Tensor<T>)> = Vec::new();
    let mut wanted = BTreeSet::new();
    module.visit(&mut |entry| {
        let (name, expected) = match entry {
            Entry::Param(p) => (p.name().to_string(), p.value().shape().to_vec()),
            Entry::Buffer(b) => (b.name().to_string(), b.value().shape().to_vec()),
            Entry::Mode(_) => return,
            Entry::Alias(name, _) => {
                wanted.insert(name);
                return;
            }
        };
        match source.get(&name) {
            None => problems.push(format!("missing tensor {name:?} (shape {expected:?})")),
            Some(key) => match read(key) {
                Ok(t) if t.shape() == expected => loaded.push((name.clone(), t)),
                Ok(t) => problems.push(format!(
                    "tensor {name:?} has shape {:?}, the model needs {expected:?}",
                    t.shape()
                )),
                Err(e) => problems.push(e.to_string()),
            },
        }
        wanted.insert(name);
    });
    for name in source
        .keys()
        .filter(|n| !wanted.contains(*n) && !ignored(n))
    {
        problems.push(format!("unexpected tensor {name:?}"));
    }
    if !problems.is_empty() {
        return Err(TensorError(problems.join("; ")));
    }
    let mut values: BTreeMap<String, Tensor<T>> = loaded.into_iter().collect();
    module.visit(&mut |entry| match entry {
        Entry::Param(p) => p.set_value(values.remove(p.name()).expect("checked above")),
        Entry::Buffer(b) => b.set_value(values.remove(b.name()).expect("checked above")),
        Entry::Mode(_) | Entry::Alias(..) => {}
    });
    Ok(())
}
