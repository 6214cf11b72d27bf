//! Checkpoints: a module's parameters and buffers saved and loaded by their PyTorch `state_dict`
//! names (spec §20.1).
//!
//! Loading is strict: every parameter and buffer must be in the file with its exact shape and
//! element type, and the file may hold nothing else except the keys PyTorch adds that carry no
//! state we use (`num_batches_tracked`). A `module.` prefix (IGEV trains under `DataParallel`) is
//! stripped. Aliases (a module registered under two names) are written under both names and
//! loaded from either (spec §3.4: `norm3` = `downsample.1`). All problems are reported at once, naming each tensor and both shapes, and nothing is
//! assigned unless all checks pass. Writes are atomic ([`write_safetensors`]).

use super::module::{Entry, Module, StateDict};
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
    load_checkpoint_file(&SafetensorsFile::open(&path)?, module)
}

/// [`load_checkpoint`] from a file already read (or embedded in the binary).
pub fn load_checkpoint_file<T: Float>(
    file: &SafetensorsFile,
    module: &dyn Module<T>,
) -> Result<BTreeMap<String, String>, TensorError> {
    let shown = file.name();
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

/// The name and shape of a parameter or buffer entry (`None` for a mode switch).
fn named_shape<T: Float>(entry: &Entry<'_, T>) -> Option<(String, Vec<usize>)> {
    match entry {
        Entry::Param(p) => Some((p.name().to_string(), p.value().shape().to_vec())),
        Entry::Buffer(b) => Some((b.name().to_string(), b.value().shape().to_vec())),
        Entry::Mode(_) => None,
        Entry::Alias(_, of) => named_shape(of),
    }
}

/// The strict load: `source` maps each state_dict name to the key `read` takes. A tensor that a
/// module lists under two names (an alias) may come from either; the file must have one of them.
fn load_from<T: Float>(
    module: &dyn Module<T>,
    source: &BTreeMap<String, String>,
    read: impl Fn(&str) -> Result<Tensor<T>, TensorError>,
) -> Result<(), TensorError> {
    // Every tensor once, by its own name, with the names it may be read from.
    let mut tensors: Vec<(String, Vec<usize>, Vec<String>)> = Vec::new();
    let mut aliases: BTreeMap<String, String> = BTreeMap::new();
    module.visit(&mut |entry| match &entry {
        Entry::Alias(alias, of) => {
            if let Some((name, _)) = named_shape(of) {
                aliases.insert(alias.clone(), name);
            }
        }
        _ => {
            if let Some((name, shape)) = named_shape(&entry) {
                tensors.push((name.clone(), shape, vec![name]));
            }
        }
    });
    for (alias, name) in &aliases {
        if let Some(t) = tensors.iter_mut().find(|t| &t.0 == name) {
            t.2.push(alias.clone());
        }
    }
    let mut problems = Vec::new();
    let mut values: BTreeMap<String, Tensor<T>> = BTreeMap::new();
    for (name, expected, names) in &tensors {
        let Some(key) = names.iter().find_map(|n| source.get(n)) else {
            problems.push(format!("missing tensor {name:?} (shape {expected:?})"));
            continue;
        };
        match read(key) {
            Ok(t) if t.shape() == expected.as_slice() => {
                values.insert(name.clone(), t);
            }
            Ok(t) => problems.push(format!(
                "tensor {name:?} has shape {:?}, the model needs {expected:?}",
                t.shape()
            )),
            Err(e) => problems.push(e.to_string()),
        }
    }
    let wanted: BTreeSet<&String> = tensors.iter().flat_map(|t| &t.2).collect();
    for name in source.keys().filter(|n| !wanted.contains(n) && !ignored(n)) {
        problems.push(format!("unexpected tensor {name:?}"));
    }
    if !problems.is_empty() {
        return Err(TensorError(problems.join("; ")));
    }
    module.visit(&mut |entry| match entry {
        Entry::Param(p) => p.set_value(values.remove(p.name()).expect("checked above")),
        Entry::Buffer(b) => b.set_value(values.remove(b.name()).expect("checked above")),
        Entry::Mode(_) | Entry::Alias(..) => {}
    });
    Ok(())
}

/// The element-wise mean of state_dicts that hold the same names with the same shapes (weight
/// averaging of checkpoints along one run). Each element is summed in `f64` over the states in
/// the order given and divided by their number, so the result depends only on that order.
pub fn average_state_dicts<T: Float>(states: &[StateDict<T>]) -> Result<StateDict<T>, TensorError> {
    let (first, rest) = states
        .split_first()
        .ok_or_else(|| TensorError("nothing to average".to_string()))?;
    for (k, state) in rest.iter().enumerate() {
        check_same_layout(first, state)
            .map_err(|e| TensorError(format!("state {}: {e}", k + 1)))?;
    }
    let n = states.len() as f64;
    let mean = first.iter().map(|(name, tensor)| {
        let values = Tensor::from_fn(tensor.shape(), |i| {
            let sum: f64 = states
                .iter()
                .map(|s| s[name].data()[i].to_f64_exact())
                .sum();
            T::from_f64_lossy(sum / n)
        });
        (name.clone(), values)
    });
    Ok(mean.collect())
}

/// An error naming the first tensor of `state` missing from, added to or shaped unlike `first`.
fn check_same_layout<T: Float>(first: &StateDict<T>, state: &StateDict<T>) -> Result<(), String> {
    if let Some(name) = first.keys().find(|k| !state.contains_key(*k)) {
        return Err(format!("{name} is missing"));
    }
    if let Some(name) = state.keys().find(|k| !first.contains_key(*k)) {
        return Err(format!("{name} is not in the first state"));
    }
    match first.iter().find(|(k, t)| state[*k].shape() != t.shape()) {
        Some((name, t)) => Err(format!(
            "{name} has shape {:?}, the first state {:?}",
            state[name].shape(),
            t.shape()
        )),
        None => Ok(()),
    }
}
