//! `dmio average`: the weight average of checkpoints of one network (e.g. the last checkpoints of
//! a fine-tuning run), written as a new model file with the first one's config.

use super::common::{check_outputs, CliError};
use crate::dmio::model::Dmio;
use crate::layers::checkpoint::{average_state_dicts, load_state_dict};
use crate::layers::Module;
use clap::Args;
use std::path::PathBuf;

/// Options of `dmio average`.
#[derive(Args, Debug)]
pub struct AverageArgs {
    /// The model files to average (at least two, all of the same config).
    #[arg(required = true, num_args = 2..)]
    pub models: Vec<PathBuf>,
    /// Where to write the averaged model (written atomically).
    #[arg(long)]
    pub out: PathBuf,
}

/// Runs `dmio average`: every parameter and buffer (BatchNorm statistics included) is the mean of
/// the files' values, in the order the files are given.
pub fn run(args: &AverageArgs) -> Result<(), CliError> {
    check_outputs([&args.out])?;
    let load = |path: &PathBuf| Dmio::<f32>::load(path, None).map_err(|e| CliError::input(e.0));
    let first = load(&args.models[0])?;
    let mut states = vec![first.state_dict()];
    for path in &args.models[1..] {
        let net = load(path)?;
        if net.config != first.config {
            return Err(CliError::input(format!(
                "{}: another config than {}",
                path.display(),
                args.models[0].display()
            )));
        }
        states.push(net.state_dict());
    }
    let mean = average_state_dicts(&states).map_err(|e| CliError::input(e.0))?;
    load_state_dict(&first, &mean).map_err(|e| CliError::Failed(e.0))?;
    first
        .save(&args.out)
        .map_err(|e| CliError::Failed(format!("{}: {}", args.out.display(), e.0)))?;
    println!(
        "averaged {} models into {}",
        states.len(),
        args.out.display()
    );
    Ok(())
}
