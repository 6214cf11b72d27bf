//! The subcommands of the `dmio` command line. Each subcommand is a module with its clap
//! `Args` struct and a `run(args) -> Result<(), CliError>`; `src/bin/dmio.rs` only dispatches.
//!
//! - [`common`]: what every subcommand shares: the error type (exit code 2 for bad input),
//!   [`common::ModelArgs`] (`--weights`, `--preset`, `--iters`, `--max-disp`, `--upscale`,
//!   `--max-memory`, `--quiet`) and checkpoint loading, the checks done before any work, the
//!   final time / peak-memory line.
//! - [`progress`]: the progress bar on stderr (shown only for runs longer than about a second).
//! - [`pipeline`]: inference stage by stage, reporting each stage and iteration.
//! - [`infer`], [`eval`]: `dmio infer` and `dmio eval`.
//! - [`memory`]: the refusal of pairs too large for the memory (`--max-memory`), from a probe run.
//! - [`average`]: `dmio average`, the weight average of checkpoints.

pub mod average;
pub mod common;
pub mod eval;
pub mod infer;
pub mod memory;
pub mod pipeline;
pub mod progress;
pub mod train;
pub mod verify;

pub use common::{CliError, ModelArgs};
