//! Training the network on two cores (issue 7): one optimiser step ([`trainer`]), its resumable
//! state ([`state`]), the data it reads ([`source`]), the run loop with checkpoints, validation
//! and the learning curve ([`run`], [`curve`]).

pub mod args;
pub mod curve;
pub mod run;
pub mod source;
pub mod state;
pub mod trainer;
pub mod validation;

use std::fmt;

/// Why a run stopped early.
#[derive(Debug, Clone, PartialEq)]
pub enum TrainError {
    /// A setting is not usable (named in the message).
    Settings(String),
    /// The loss or the gradient of a step was NaN or infinite; nothing was written for it.
    NotFinite {
        /// The step's index (0-based).
        step: u64,
        /// What was not finite: `loss` or `gradient`.
        what: &'static str,
    },
    /// A checkpoint could not be read or written.
    Checkpoint(String),
    /// Training data could not be read.
    Data(String),
    /// The curve or the plot could not be written.
    Output(String),
}

impl fmt::Display for TrainError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            TrainError::NotFinite { step, what } => write!(
                f,
                "step {step}: the {what} is not finite; stopped before writing anything for this step"
            ),
            TrainError::Settings(m)
            | TrainError::Checkpoint(m)
            | TrainError::Data(m)
            | TrainError::Output(m) => f.write_str(m),
        }
    }
}

impl std::error::Error for TrainError {}
