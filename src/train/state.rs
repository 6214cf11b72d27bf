//! The resumable state of a run, in one safetensors file written atomically: the weights and
//! buffers (`model.<name>`), AdamW's moments (`adam.m.<name>`, `adam.v.<name>`), and in the
//! metadata the network config, the run settings, the step (which is also the data cursor: the
//! batch of step `k` and its bridge times are pure functions of the seed and `k`) and each
//! parameter's AdamW step count. Nothing else carries state, so a run resumed from this file
//! continues bit for bit. The metadata also keeps how often the run checkpoints and validates
//! ([`saved_options`]), which touches no number of the training.

use super::args::TrainArgs;
use super::run::RunOptions;
use super::trainer::Trainer;
use super::TrainError;
use crate::dmio::checkpoint::CONFIG_KEY;
use crate::dmio::config::Config;
use crate::dmio::model::Dmio;
use crate::layers::checkpoint::load_state_dict;
use crate::layers::optim::ParamState;
use crate::layers::Module;
use crate::tensor::io::{write_safetensors, SafetensorsFile};
use crate::tensor::{Tensor, TensorError};
use serde_json::{json, Value};
use std::collections::BTreeMap;
use std::path::Path;

/// The metadata key of the run settings and position.
const RUN_KEY: &str = "run";

/// Writes the trainer's whole state to `path` (atomically), with the run's `options` but
/// `stop_at` (read back by [`saved_options`]).
pub fn save_state(path: &Path, trainer: &Trainer, options: &RunOptions) -> Result<(), TensorError> {
    let model = trainer.net.state_dict();
    let optimizer = trainer.optimizer.state();
    let mut named: Vec<(String, &Tensor<f32>)> = model
        .iter()
        .map(|(n, t)| (format!("model.{n}"), t))
        .collect();
    for s in &optimizer {
        if let Some((m, v)) = &s.moments {
            named.push((format!("adam.m.{}", s.name), m));
            named.push((format!("adam.v.{}", s.name), v));
        }
    }
    let steps: Vec<u64> = optimizer.iter().map(|s| s.steps).collect();
    let run = json!({
        "args": trainer.args.to_json(),
        "step": trainer.steps_done(),
        "adam_steps": steps,
        "options": {
            "checkpoint_every": options.checkpoint_every,
            "validate_every": options.validate_every,
            "validate_iters": options.validate_iters,
            "validate_scenes": options.validate_scenes,
        },
    });
    let mut meta = BTreeMap::new();
    meta.insert(
        CONFIG_KEY.to_string(),
        trainer.net.config.to_json().to_string(),
    );
    meta.insert(RUN_KEY.to_string(), run.to_string());
    let refs: Vec<(&str, &Tensor<f32>)> = named.iter().map(|(n, t)| (n.as_str(), *t)).collect();
    write_safetensors(path, &refs, &meta)
}

/// Reads a state written by [`save_state`] and rebuilds the trainer at its step.
pub fn load_state(path: &Path) -> Result<Trainer, TrainError> {
    let shown = path.display();
    let bad = |e: String| TrainError::Checkpoint(format!("{shown}: {e}"));
    let file = SafetensorsFile::open(path).map_err(|e| TrainError::Checkpoint(e.0))?;
    let meta = file.metadata().map_err(|e| TrainError::Checkpoint(e.0))?;
    let config_text = meta
        .get(CONFIG_KEY)
        .ok_or(bad("no network config".into()))?;
    let config = Config::from_json(config_text).map_err(|e| bad(e.to_string()))?;
    let run: Value = meta
        .get(RUN_KEY)
        .and_then(|t| serde_json::from_str(t).ok())
        .ok_or(bad("no run settings: not a training state".into()))?;
    let args = TrainArgs::from_json(&run["args"]).map_err(bad)?;
    let step = run["step"].as_u64().ok_or(bad("no step".into()))?;
    let adam_steps: Vec<u64> = run["adam_steps"]
        .as_array()
        .map(|a| a.iter().filter_map(Value::as_u64).collect())
        .ok_or(bad("no optimiser step counts".into()))?;

    let net = Dmio::new(config, args.seed);
    let tensors = file.tensors().map_err(|e| TrainError::Checkpoint(e.0))?;
    let mut model = BTreeMap::new();
    for name in tensors.names() {
        if let Some(key) = name.strip_prefix("model.") {
            let t = file
                .tensor::<f32>(name)
                .map_err(|e| TrainError::Checkpoint(e.0))?;
            model.insert(key.to_string(), t);
        }
    }
    load_state_dict(&net, &model).map_err(|e| bad(e.0))?;
    let mut trainer = Trainer::resume(net, args, step);
    let names: Vec<String> = trainer
        .optimizer
        .params()
        .iter()
        .map(|p| p.name().to_string())
        .collect();
    if names.len() != adam_steps.len() {
        return Err(bad(
            "optimiser step counts do not match the parameters".into()
        ));
    }
    let mut state = Vec::with_capacity(names.len());
    for (name, steps) in names.into_iter().zip(adam_steps) {
        let moments = match steps {
            0 => None,
            _ => {
                let read = |k: &str| {
                    file.tensor::<f32>(&format!("adam.{k}.{name}"))
                        .map_err(|e| TrainError::Checkpoint(e.0))
                };
                Some((read("m")?, read("v")?))
            }
        };
        state.push(ParamState {
            name,
            steps,
            moments,
        });
    }
    trainer.optimizer.restore(state).map_err(bad)?;
    Ok(trainer)
}

/// The options of the run whose state `path` holds, as its last checkpoint saved them
/// (`stop_at` is `None`); `None` for a state written before the options were kept.
pub fn saved_options(path: &Path) -> Result<Option<RunOptions>, TrainError> {
    let shown = path.display();
    let bad = |what: &str| TrainError::Checkpoint(format!("{shown}: {what}"));
    let file = SafetensorsFile::open(path).map_err(|e| TrainError::Checkpoint(e.0))?;
    let meta = file.metadata().map_err(|e| TrainError::Checkpoint(e.0))?;
    let run: Value = meta
        .get(RUN_KEY)
        .and_then(|t| serde_json::from_str(t).ok())
        .ok_or(bad("no run settings: not a training state"))?;
    let Some(options) = run.get("options") else {
        return Ok(None);
    };
    let number = |key: &str| {
        options[key]
            .as_u64()
            .ok_or(bad(&format!("the saved option `{key}` is not a count")))
    };
    Ok(Some(RunOptions {
        checkpoint_every: number("checkpoint_every")?,
        validate_every: number("validate_every")?,
        validate_iters: number("validate_iters")? as usize,
        validate_scenes: number("validate_scenes")? as usize,
        stop_at: None,
    }))
}
