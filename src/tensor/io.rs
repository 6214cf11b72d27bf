//! Reading and writing tensors as safetensors files, with errors that name the file and the tensor.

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

    /// A file already in memory (e.g. embedded in the binary); `name` stands for its path in
    /// messages.
    pub fn from_bytes(name: &str, bytes: Vec<u8>) -> Self {
        Self {
            path: name.to_string(),
            bytes,
        }
    }

    /// The name given in messages (the path it was read from).
    pub fn name(&self) -> &str {
        &self.path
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

/// Writes named tensors as a safetensors file, byte-for-byte deterministic: the header lists the
/// metadata and the tensors in sorted name order (JSON objects with sorted keys), and the data
/// follows in the same order. The file appears atomically: it is written to a temporary file in
/// the same directory, flushed to disk, and renamed over `path`, so a crash never leaves a
/// half-written file.
pub fn write_safetensors<T: Float>(
    path: impl AsRef<Path>,
    tensors: &[(&str, &Tensor<T>)],
    metadata: &BTreeMap<String, String>,
) -> Result<(), TensorError> {
    let path = path.as_ref();
    let bytes = encode_safetensors(tensors, metadata)?;
    let shown = path.display();
    let tmp = path.with_file_name(format!(
        ".{}.tmp-{}",
        path.file_name()
            .map(|n| n.to_string_lossy())
            .unwrap_or_default(),
        std::process::id()
    ));
    let write = || -> std::io::Result<()> {
        use std::io::Write;
        let mut file = std::fs::File::create(&tmp)?;
        file.write_all(&bytes)?;
        file.sync_all()?;
        std::fs::rename(&tmp, path)
    };
    write().map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        TensorError(format!("{shown}: cannot write: {e}"))
    })
}

/// The safetensors encoding: u64 little-endian header length, the JSON header padded with spaces
/// to a multiple of 8, then the little-endian data of each tensor.
fn encode_safetensors<T: Float>(
    tensors: &[(&str, &Tensor<T>)],
    metadata: &BTreeMap<String, String>,
) -> Result<Vec<u8>, TensorError> {
    let mut sorted: Vec<&(&str, &Tensor<T>)> = tensors.iter().collect();
    sorted.sort_by_key(|(name, _)| *name);
    if let Some(pair) = sorted.windows(2).find(|w| w[0].0 == w[1].0) {
        return Err(TensorError(format!(
            "tensor name {:?} appears twice",
            pair[0].0
        )));
    }
    let dtype = match T::NAME {
        "f32" => "F32",
        _ => "F64",
    };
    let mut header = serde_json::Map::new();
    if !metadata.is_empty() {
        header.insert("__metadata__".into(), serde_json::json!(metadata));
    }
    let mut data = Vec::new();
    for (name, tensor) in &sorted {
        let bytes = T::to_le_bytes_vec(tensor.data());
        let offsets = [data.len(), data.len() + bytes.len()];
        header.insert(
            name.to_string(),
            serde_json::json!({"dtype": dtype, "shape": tensor.shape(), "data_offsets": offsets}),
        );
        data.extend(bytes);
    }
    let mut head = serde_json::to_vec(&header).map_err(|e| TensorError(format!("header: {e}")))?;
    head.resize(head.len().div_ceil(8) * 8, b' ');
    let mut out = (head.len() as u64).to_le_bytes().to_vec();
    out.extend(head);
    out.extend(data);
    Ok(out)
}
