//! Model checkpoints: the weights and buffers of a [`Dmio`] with its [`Config`] as JSON in the
//! safetensors metadata (key `config`), so that a file says what network it holds. A bare
//! state_dict (e.g. converted from the official IGEV `.pth`) loads with a config given by the
//! caller.

use super::config::Config;
use super::model::Dmio;
use crate::layers::checkpoint::{load_checkpoint_file, save_checkpoint};
use crate::tensor::io::SafetensorsFile;
use crate::tensor::{Float, TensorError};
use std::collections::BTreeMap;
use std::path::Path;

/// The metadata key holding the config.
pub const CONFIG_KEY: &str = "config";

impl<T: Float> Dmio<T> {
    /// Writes the weights, buffers and config (atomically, deterministic bytes).
    pub fn save(&self, path: impl AsRef<Path>) -> Result<(), TensorError> {
        let mut meta = BTreeMap::new();
        meta.insert(CONFIG_KEY.to_string(), self.config.to_json().to_string());
        save_checkpoint(path, self, &meta)
    }

    /// Reads a checkpoint written by [`Dmio::save`]: its config (validated; an error names the
    /// bad field) and then, strictly, every tensor. `fallback` is used for a file without a
    /// config (a bare state_dict); without either it is an error.
    pub fn load(path: impl AsRef<Path>, fallback: Option<Config>) -> Result<Self, TensorError> {
        Self::load_file(&SafetensorsFile::open(&path)?, fallback)
    }

    /// [`Dmio::load`] from a file already read (or embedded in the binary).
    pub fn load_file(
        file: &SafetensorsFile,
        fallback: Option<Config>,
    ) -> Result<Self, TensorError> {
        let shown = file.name();
        let meta = file.metadata()?;
        let config = match (meta.get(CONFIG_KEY), fallback) {
            (Some(text), _) => {
                Config::from_json(text).map_err(|e| TensorError(format!("{shown}: {e}")))?
            }
            (None, Some(config)) => config,
            (None, None) => {
                return Err(TensorError(format!(
                    "{shown}: no config in the file; name a preset for a bare state_dict"
                )))
            }
        };
        config
            .validate()
            .map_err(|e| TensorError(format!("{shown}: {e}")))?;
        let net = Dmio::new(config, 0);
        load_checkpoint_file(file, &net)?;
        Ok(net)
    }
}
