//! The run loop: steps, validation at the start, every `validate_every` steps and after the
//! run's last step (when that is not a multiple of `validate_every`), and a checkpoint every
//! `checkpoint_every` steps, at the end, and when interrupted. A checkpoint is the state file
//! `state.safetensors` (resumable, [`super::state`]), then the weights alone as
//! `model.safetensors` (what `dmio infer` reads) and the redrawn `curve.png`; each is replaced
//! atomically, so a run killed at any moment resumes from its last checkpoint.

use super::curve::{Curve, Validation};
use super::source::Batch;
use super::state::save_state;
use super::trainer::{StepStats, Trainer};
use super::validation::score;
use super::{source::BatchSource, TrainError};
use crate::layers::Module;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

/// A fixed set of pairs the run is measured on (never trained on).
pub struct ValidationSet {
    /// The name in `val.csv` and on the plot (e.g. `procedural`, `aloe/4`).
    pub name: String,
    /// Pairs of any size (inference pads them, spec §4); `valid` marks the ground truth to score.
    pub pairs: Vec<Batch>,
}

/// How often the loop validates and checkpoints, and where it stops. Each checkpoint keeps all
/// but `stop_at` ([`super::state::saved_options`]), so that a resumed run can go on as it went.
#[derive(Clone, Debug, PartialEq)]
pub struct RunOptions {
    /// Steps between checkpoints (0 counts as 1); there is also one at the end and on an interrupt.
    pub checkpoint_every: u64,
    /// Steps between validations; the run also validates at its start and after its last step
    /// (not where `stop_at` pauses it, so a paused and resumed run validates where the
    /// uninterrupted run does). 0 turns validation off.
    pub validate_every: u64,
    /// Update iterations at validation.
    pub validate_iters: usize,
    /// How many procedural scenes the caller's validation set holds (the loop validates on the
    /// sets it is given; this is kept with the checkpoint for the caller).
    pub validate_scenes: usize,
    /// Stop (with a checkpoint) once this many steps are done, before the run's end: a stretch of
    /// a longer run. The numbers are those of the uninterrupted run.
    pub stop_at: Option<u64>,
}

/// What the loop tells its caller as it goes.
pub enum Event<'a> {
    /// A step is done: its statistics and its duration in seconds (batch loading excluded).
    Step(&'a StepStats, f64),
    /// A validation set has been scored.
    Validation(&'a Validation),
    /// A checkpoint has been written after this many steps.
    Checkpoint(u64),
}

/// How a run ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Outcome {
    /// All steps of the run are done.
    Finished,
    /// Stopped at `stop_at`.
    Paused,
    /// Stopped by the interrupt flag (Ctrl-C), after a checkpoint.
    Interrupted,
}

/// Runs `trainer` from its current step, writing into `out` (which must exist).
pub fn run(
    trainer: &mut Trainer,
    source: &dyn BatchSource,
    validation: &[ValidationSet],
    out: &Path,
    options: &RunOptions,
    interrupt: &AtomicBool,
    report: &mut dyn FnMut(Event),
) -> Result<Outcome, TrainError> {
    let mut curve = Curve::open(out, trainer.steps_done())?;
    let end = options
        .stop_at
        .map_or(trainer.args.steps, |s| s.min(trainer.args.steps));
    if trainer.steps_done() == 0 && options.validate_every > 0 {
        validate_all(trainer, validation, options, &mut curve, report)?;
    }
    while trainer.steps_done() < end {
        let batch = source.batch(trainer.steps_done())?;
        let started = Instant::now();
        let stats = trainer.step(&batch)?;
        let seconds = started.elapsed().as_secs_f64();
        curve.step(&stats, seconds)?;
        report(Event::Step(&stats, seconds));
        let done = trainer.steps_done();
        let last = done == trainer.args.steps;
        if options.validate_every > 0 && (done.is_multiple_of(options.validate_every) || last) {
            validate_all(trainer, validation, options, &mut curve, report)?;
        }
        let interrupted = interrupt.load(Ordering::SeqCst);
        if done.is_multiple_of(options.checkpoint_every.max(1)) || done == end || interrupted {
            checkpoint(trainer, options, &mut curve, out)?;
            report(Event::Checkpoint(done));
        }
        if interrupted {
            return Ok(Outcome::Interrupted);
        }
    }
    Ok(match trainer.steps_done() == trainer.args.steps {
        true => Outcome::Finished,
        false => Outcome::Paused,
    })
}

/// Writes the state (with the options), the weights and the plot.
fn checkpoint(
    trainer: &Trainer,
    options: &RunOptions,
    curve: &mut Curve,
    out: &Path,
) -> Result<(), TrainError> {
    curve.sync()?;
    let fail = |e: crate::tensor::TensorError| TrainError::Checkpoint(e.0);
    save_state(&out.join("state.safetensors"), trainer, options).map_err(fail)?;
    trainer
        .net
        .save(out.join("model.safetensors"))
        .map_err(fail)?;
    curve.plot()
}

fn validate_all(
    trainer: &Trainer,
    validation: &[ValidationSet],
    options: &RunOptions,
    curve: &mut Curve,
    report: &mut dyn FnMut(Event),
) -> Result<(), TrainError> {
    for set in validation {
        let (epe, bad2) = evaluate(trainer, set, options.validate_iters);
        let v = Validation {
            step: trainer.steps_done(),
            set: set.name.clone(),
            epe,
            bad2,
        };
        curve.validation(&v)?;
        report(Event::Validation(&v));
    }
    Ok(())
}

/// [`score`] in evaluation mode, back to the training mode after (IGEV re-applies `freeze_bn`
/// after every validation, spec §18.4).
fn evaluate(trainer: &Trainer, set: &ValidationSet, iters: usize) -> (f64, f64) {
    let net = &trainer.net;
    net.set_training(false);
    let scores = score(net, set, iters);
    trainer.training_mode();
    scores
}
