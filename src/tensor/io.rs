//! Reading tensors from safetensors files, with errors that name the file and the tensor.

use super::{Float, Tensor, TensorError};
use safetensors::SafeTensors;
use std::collections::BTreeMap;
use std::path::Path;

/// The bytes of a safetensors file; parse with [`SafetensorsFile::tensors`].
pub struct SafetensorsFile {
    path: String,
    bytes: Vec<u8>,
}

impl SafetensorsFile {
    /// Reads the whole file.
    pub fn open(path: impl AsRef<Path>) -> Result<Self, TensorError> {
        let path = path.as_ref().display().to_string();
        let bytes =
            std::fs::read(&path).map_err(|e| TensorError(format!("{path}: cannot read: {e}")))?;
        Ok(Self { path, bytes })
    }

    /// The parsed header and tensor views.
    pub fn tensors(&self) -> Result<SafeTensors<'_>, TensorError> {
        SafeTensors::deserialize(&self.bytes)
            .map_err(|e| TensorError(format!("{}: not a valid safetensors file: {e}", self.path)))
    }

    /// The string metadata of the header (empty if none).
    pub fn metadata(&self) -> Result<BTreeMap<String, String>, TensorError> {
        let (_, header) = SafeTensors::read_metadata(&self.bytes).map_err(|e| {
            TensorError(format!("{}: not a valid safetensors file: {e}", self.path))
        })?;
        Ok(header
            .metadata()
            .clone()
            .unwrap_or_default()
            .into_iter()
            .collect())
    }

    /// The tensor `name`, which must be stored with element type `T`.
    pub fn tensor<T: Float>(&self, name: &str) -> Result<Tensor<T>, TensorError> {
        let tensors = self.tensors()?;
        let view = tensors
            .tensor(name)
            .map_err(|_| TensorError(format!("{}: no tensor named {name:?}", self.path)))?;
        if view.dtype() != T::DTYPE {
            return Err(TensorError(format!(
                "{}: tensor {name:?} is {:?}, expected {}",
                self.path,
                view.dtype(),
                T::NAME
            )));
        }
        Tensor::try_new(view.shape(), T::from_le_bytes_slice(view.data()))
            .map_err(|e| TensorError(format!("{}: tensor {name:?}: {e}", self.path)))
    }
}
