//! The model dmio ships (issue 8): `weights/dmio-tiny.safetensors`, a `tiny` DMIO trained on
//! procedural scenes only, embedded in the library at build time so that a fresh clone infers
//! without a download or a path. How it was trained, and how to reproduce it bit for bit, is in
//! `weights/RECIPE.md`.

use super::model::Dmio;
use crate::tensor::io::SafetensorsFile;
use crate::tensor::TensorError;

/// How the bundled checkpoint is named in messages (its path in the repository).
pub const BUNDLED_NAME: &str = "bundled weights (weights/dmio-tiny.safetensors)";

/// The bytes of `weights/dmio-tiny.safetensors` (weights, buffers and config).
static BUNDLED_BYTES: &[u8] = include_bytes!("../../weights/dmio-tiny.safetensors");

/// The bundled checkpoint as a file in memory.
pub fn bundled_file() -> SafetensorsFile {
    SafetensorsFile::from_bytes(BUNDLED_NAME, BUNDLED_BYTES.to_vec())
}

/// The bundled network (f32, in training mode as [`Dmio::new`] leaves it: call
/// `set_training(false)` before inference).
pub fn bundled() -> Result<Dmio<f32>, TensorError> {
    Dmio::load_file(&bundled_file(), None)
}
