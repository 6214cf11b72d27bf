//! Checking another backend against this one (`dmio verify`). A reference file is a safetensors
//! file holding:
//! - metadata `config`: the network config as JSON ([`Config::to_json`]), and `iters`: the number
//!   of update iterations;
//! - `model.<name>`: every parameter and buffer under its state_dict name (optional when the
//!   weights are given separately);
//! - `input.left`, `input.right`: the pair `[B, 3, H, W]` in `[0, 255]`;
//! - any subset of the intermediate tensors named in [`super::trace`] (`d0`, `disp.2`, `final`…).
//!
//! [`verify`] runs the same inference in `T` and compares every intermediate the file holds.

use super::config::Config;
use super::model::Dmio;
use crate::layers::checkpoint::load_state_dict;
use crate::tensor::io::SafetensorsFile;
use crate::tensor::{Float, Tensor, TensorError};
use std::collections::BTreeMap;
use std::path::Path;

/// How one reference tensor compares with ours.
#[derive(Clone, Debug, PartialEq)]
pub struct TensorDiff {
    /// The intermediate's name (as in `super::trace`).
    pub name: String,
    /// Its shape (the same in both).
    pub shape: Vec<usize>,
    /// The largest absolute difference (infinite where either value is NaN).
    pub max_abs: f64,
    /// `max_abs` over the reference tensor's largest magnitude.
    pub max_rel: f64,
    /// The first (row-major) index where the two differ by more than the tolerance.
    pub first_difference: Option<Vec<usize>>,
}

/// A reference file's contents, read and checked.
pub struct Reference {
    /// The network config from the metadata `config`, validated.
    pub config: Config,
    /// Update iterations from the metadata `iters` (1 to 32).
    pub iters: usize,
    /// `input.left`: the left image `[B, 3, H, W]` in `[0, 255]`, `H, W ≥ 32`.
    pub left: Tensor<f32>,
    /// `input.right`: the right image, the shape of `left`.
    pub right: Tensor<f32>,
    /// `model.*` tensors with the prefix removed (empty if the file has none).
    pub weights: BTreeMap<String, Tensor<f32>>,
    /// The intermediates, in file (sorted name) order.
    pub tensors: Vec<(String, Tensor<f32>)>,
}

impl Reference {
    /// Reads a reference file; every problem names the file and the key.
    pub fn read(path: &Path) -> Result<Self, TensorError> {
        let shown = path.display().to_string();
        let bad = |m: String| TensorError(format!("{shown}: {m}"));
        let file = SafetensorsFile::open(path)?;
        let meta = file.metadata()?;
        let text = meta
            .get("config")
            .ok_or_else(|| bad("no `config` in the metadata".into()))?;
        let config = Config::from_json(text).map_err(|e| bad(e.to_string()))?;
        config.validate().map_err(|e| bad(e.to_string()))?;
        let iters = meta
            .get("iters")
            .and_then(|t| t.parse::<usize>().ok())
            .filter(|n| (1..=32).contains(n))
            .ok_or_else(|| bad("metadata `iters` must be an integer from 1 to 32".into()))?;
        let names: Vec<String> = {
            let mut n: Vec<String> = file.tensors()?.names().into_iter().cloned().collect();
            n.sort();
            n
        };
        let read = |name: &str| file.tensor::<f32>(name);
        let (mut weights, mut tensors) = (BTreeMap::new(), Vec::new());
        for name in &names {
            if let Some(key) = name.strip_prefix("model.") {
                weights.insert(key.to_string(), read(name)?);
            } else if !name.starts_with("input.") {
                tensors.push((name.clone(), read(name)?));
            }
        }
        let input = |name: &str| {
            let t = read(name).map_err(|_| bad(format!("no `{name}` tensor")))?;
            match t.shape() {
                [_, 3, h, w] if *h >= 32 && *w >= 32 => Ok(t),
                s => Err(bad(format!(
                    "`{name}` has shape {s:?}, not [B, 3, H ≥ 32, W ≥ 32]"
                ))),
            }
        };
        let (left, right) = (input("input.left")?, input("input.right")?);
        if left.shape() != right.shape() {
            return Err(bad(format!(
                "`input.left` {:?} and `input.right` {:?} differ in shape",
                left.shape(),
                right.shape()
            )));
        }
        Ok(Self {
            config,
            iters,
            left,
            right,
            weights,
            tensors,
        })
    }

    /// The network of the file's config in `T` with `weights` (the file's own unless given),
    /// loaded strictly.
    pub fn network<T: Float>(
        &self,
        weights: Option<&BTreeMap<String, Tensor<f32>>>,
    ) -> Result<Dmio<T>, TensorError> {
        let weights = weights.unwrap_or(&self.weights);
        if weights.is_empty() {
            return Err(TensorError(
                "the reference has no model.* tensors; give the weights separately".into(),
            ));
        }
        let net = Dmio::<T>::new(self.config.clone(), 0);
        let converted: BTreeMap<String, Tensor<T>> = weights
            .iter()
            .map(|(k, v)| (k.clone(), convert(v)))
            .collect();
        load_state_dict(&net, &converted)?;
        crate::layers::Module::set_training(&net, false);
        Ok(net)
    }
}

/// `x` in another float type (f32 → f64 is exact).
fn convert<T: Float>(x: &Tensor<f32>) -> Tensor<T> {
    Tensor::new(
        x.shape(),
        x.data()
            .iter()
            .map(|&v| T::from_f64_lossy(v as f64))
            .collect(),
    )
}

/// Runs the reference's inference with `net` and compares every intermediate the file holds. A
/// name we do not produce, or a shape that differs, is an error naming the tensor.
pub fn verify<T: Float>(
    reference: &Reference,
    net: &Dmio<T>,
    tol: f64,
) -> Result<Vec<TensorDiff>, TensorError> {
    let ours: BTreeMap<String, Tensor<T>> = net
        .trace(
            &convert(&reference.left),
            &convert(&reference.right),
            reference.iters,
        )
        .into_iter()
        .collect();
    reference
        .tensors
        .iter()
        .map(|(name, theirs)| {
            let mine = ours.get(name).ok_or_else(|| {
                TensorError(format!(
                    "`{name}` is not an intermediate dmio produces (see `dmio verify --help`)"
                ))
            })?;
            if mine.shape() != theirs.shape() {
                return Err(TensorError(format!(
                    "`{name}`: the reference has shape {:?}, dmio computes {:?}",
                    theirs.shape(),
                    mine.shape()
                )));
            }
            Ok(compare(name, mine, theirs, tol))
        })
        .collect()
}

/// Max absolute and relative error of `ours` against `theirs`, and the first index off by more
/// than `tol` relative to the reference's largest magnitude (NaN anywhere counts as a difference).
fn compare<T: Float>(name: &str, ours: &Tensor<T>, theirs: &Tensor<f32>, tol: f64) -> TensorDiff {
    let scale = theirs
        .data()
        .iter()
        .fold(0.0f64, |m, &v| m.max((v as f64).abs()))
        .max(f64::MIN_POSITIVE);
    let (mut max_abs, mut first) = (0.0f64, None);
    for (i, (&a, &b)) in ours.data().iter().zip(theirs.data()).enumerate() {
        let e = (a.to_f64_exact() - b as f64).abs();
        let e = if e.is_nan() { f64::INFINITY } else { e };
        max_abs = max_abs.max(e);
        if first.is_none() && e > tol * scale {
            first = Some(unravel(i, theirs.shape()));
        }
    }
    TensorDiff {
        name: name.to_string(),
        shape: theirs.shape().to_vec(),
        max_abs,
        max_rel: max_abs / scale,
        first_difference: first,
    }
}

/// The multi-index of flat position `i` in a row-major `shape`.
fn unravel(mut i: usize, shape: &[usize]) -> Vec<usize> {
    let mut index = vec![0; shape.len()];
    for (d, &n) in shape.iter().enumerate().rev() {
        index[d] = i % n.max(1);
        i /= n.max(1);
    }
    index
}
