//! `dmio train`: trains a preset on procedural scenes or a dataset, with a progress bar,
//! validation, checkpoints every K steps and on Ctrl-C, and `--resume`.

use super::common::{peak_memory_mib, CliError};
use super::memory::{check_max_memory, check_training_memory};
use crate::data::{Photos, SceneGenerator, SceneParams};
use crate::train::args::{parse_training, DataSpec, TrainArgs};
use crate::train::run::{run as run_loop, Event, Outcome, RunOptions, ValidationSet};
use crate::train::source::{BatchSource, DatasetSource, DepthScaledSource, ProceduralSource};
use crate::train::state::{load_state, saved_options};
use crate::train::trainer::Trainer;
use crate::train::validation::{aloe_set, procedural_set, VALIDATION_SEED};
use crate::train::TrainError;
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// Options of `dmio train`. With `--resume DIR` the run's own settings (kept in its checkpoint)
/// are used and the settings options may not be given; its checkpoint and validation options
/// are kept too unless given.
#[derive(Args, Debug)]
pub struct TrainCliArgs {
    /// Network preset: igev, dmio, tiny or tiny-igev.
    #[arg(long)]
    pub preset: Option<String>,
    /// Training data: procedural, sceneflow, kitti or middlebury.
    #[arg(long)]
    pub data: Option<String>,
    /// Root folder of the dataset (official layout, spec §18.2).
    #[arg(long)]
    pub root: Option<PathBuf>,
    /// Total optimiser steps of the run (fixes the one-cycle schedule).
    #[arg(long)]
    pub steps: Option<u64>,
    /// Pairs per optimiser step (default 4).
    #[arg(long)]
    pub batch: Option<usize>,
    /// Training crop: height and width, multiples of 32.
    #[arg(long, num_args = 2, value_names = ["H", "W"])]
    pub crop: Option<Vec<usize>>,
    /// Update iterations per training forward.
    #[arg(long)]
    pub iters: Option<usize>,
    /// Maximum learning rate.
    #[arg(long)]
    pub lr: Option<f64>,
    /// Seed of the weights, the data stream and the bridge times (default 0).
    #[arg(long)]
    pub seed: Option<u64>,
    /// What each training iteration is fed: teacher-forced (the bridge state from the ground
    /// truth, spec §15.3) or self-fed (the previous prediction, as IGEV). Default: the preset's.
    #[arg(long, value_name = "MODE")]
    pub training_mode: Option<String>,
    /// Re-project each inference state onto the bridge (spec §15.4); stored in the checkpoint.
    #[arg(long)]
    pub reproject: bool,
    /// Procedural scenes: the background's centre disparity lies in this lowest fraction of the
    /// disparity range (default 0.5; 1: anywhere, so near surfaces can fill the view).
    #[arg(long, value_name = "F")]
    pub background_depth: Option<f64>,
    /// Procedural scenes: shape radii as fractions of the crop height (default 0.06 0.4).
    #[arg(long, num_args = 2, value_names = ["LO", "HI"])]
    pub shape_radius: Option<Vec<f64>>,
    /// Procedural scenes: short side over long side of the shapes (default 0.35 1; a low LO
    /// makes thin strips, like leaves).
    #[arg(long, num_args = 2, value_names = ["LO", "HI"])]
    pub shape_aspect: Option<Vec<f64>>,
    /// Procedural scenes: render each pixel's colour as the mean of S × S sub-pixel samples
    /// (1 to 4; default 1, the pixel centre alone), so that edges and fine texture look as in a
    /// photograph.
    #[arg(long, value_name = "S")]
    pub supersample: Option<usize>,
    /// Procedural scenes: reduce each view F times (box filter) and enlarge it back (bilinear),
    /// so that the pairs look like a photograph F times smaller seen with `dmio infer --upscale
    /// F` (1 to 4, dividing the crop; default 1, off). The ground truth stays exact.
    #[arg(long, value_name = "F")]
    pub upscaled: Option<usize>,
    /// Procedural scenes: how far a noise texture's colours span between its two random colours
    /// (default 0.15 1; a low LO gives nearly textureless surfaces, like leaves or painted walls).
    #[arg(long, num_args = 2, value_names = ["LO", "HI"])]
    pub noise_contrast: Option<Vec<f64>>,
    /// Procedural scenes: every ground-truth disparity lies in this range, in pixels (default
    /// 1 80). Beyond the preset's max_disp, the loss counts those pixels only with
    /// --loss-max-disp.
    #[arg(long, num_args = 2, value_names = ["LO", "HI"])]
    pub scene_disparity: Option<Vec<f64>>,
    /// Start from these weights (a dmio model file of the same config) instead of a seeded
    /// initialisation: a fine-tuning stage after another run, with its own schedule and optimiser.
    #[arg(long, value_name = "WEIGHTS")]
    pub init: Option<PathBuf>,
    /// With --init: draw these top-level modules (e.g. update_block) afresh from --seed, keeping
    /// the other weights of the file.
    #[arg(long, value_name = "MODULE", num_args = 1..)]
    pub reinit: Vec<String>,
    /// Leave the parameters of these top-level modules (e.g. feature, cost_agg) as they are and
    /// train the rest.
    #[arg(long, value_name = "MODULE", num_args = 1..)]
    pub freeze: Vec<String>,
    /// The --freeze modules' BatchNorms also keep their running statistics (evaluation mode),
    /// so that the frozen part computes in training what it computes at inference.
    #[arg(long)]
    pub freeze_statistics: bool,
    /// Let the context network's (cnet's) BatchNorms use batch statistics during training
    /// instead of IGEV's freeze_bn, which keeps every 2-D BatchNorm at its running statistics.
    #[arg(long)]
    pub context_batch_stats: bool,
    /// Add the matching loss with this weight: the cross-entropy of the matching descriptors'
    /// correlation over each pixel's disparity range at its true match (not the paper's loss).
    #[arg(long, value_name = "WEIGHT")]
    pub matching_loss: Option<f64>,
    /// Add a full-resolution refinement of this width after the last upsampling (not the
    /// paper's): a residual network on the disparity, the left image and the photometric error.
    /// With --init from a network without one, it is drawn from --seed; from one with a
    /// narrower refinement, that one fills its first channels and the new channels start
    /// hidden, so the network computes what the file's did.
    #[arg(long, value_name = "CHANNELS")]
    pub refinement: Option<usize>,
    /// The refinement slides each disparity towards the lowest or highest disparity within this
    /// many pixels (default 4); with --init it may differ from the file's.
    #[arg(long, value_name = "PIXELS")]
    pub refinement_radius: Option<usize>,
    /// Run the refinement this many times, each pass on the previous one's answer (default 1,
    /// at most 16); with --init it may differ from the file's.
    #[arg(long, value_name = "P")]
    pub refinement_passes: Option<usize>,
    /// Build each training step's cost volume at one of these depths (pixels, multiples of 32),
    /// drawn from --seed (not the paper's), so that the network learns to ignore empty levels and
    /// can later run with a deeper volume (`dmio infer --max-disp`). The saved network, the loss
    /// and the validation keep the preset's max_disp. Default: the preset's depth in every step.
    #[arg(long, value_name = "M", num_args = 1..)]
    pub volume_depths: Vec<usize>,
    /// The loss counts the pixels whose ground truth is below this many pixels, and SSIM's data
    /// range is this (not the paper's; default: the preset's max_disp, IGEV's rule), so that
    /// scenes deeper than the preset (--scene-disparity) are learnt. The validation runs at the
    /// preset's max_disp and counts every valid pixel, as `dmio eval` does.
    #[arg(long, value_name = "PIXELS")]
    pub loss_max_disp: Option<usize>,
    /// With --volume-depths: each step's procedural scenes follow its volume's depth D (not the
    /// paper's): their disparity range and the loss's bound are those of the preset's depth times
    /// D over it (1-80 px at 96, 1.3-107 px at 128). The validation keeps the preset's scenes.
    #[arg(long)]
    pub scenes_follow_depth: bool,
    /// Output folder (created; must not hold a run already).
    #[arg(long, required_unless_present = "resume")]
    pub out: Option<PathBuf>,
    /// Continue the run in this folder from its last checkpoint.
    #[arg(long, conflicts_with = "out")]
    pub resume: Option<PathBuf>,
    /// Steps between checkpoints [default: 50; a resumed run: its own].
    #[arg(long, value_name = "STEPS")]
    pub checkpoint_every: Option<u64>,
    /// Steps between validations, 0 for none; there is also one at the start and one after the
    /// last step [default: 100; a resumed run: its own].
    #[arg(long, value_name = "STEPS")]
    pub validate_every: Option<u64>,
    /// Procedural validation scenes [default: 8; a resumed run: its own].
    #[arg(long, value_name = "N")]
    pub validate_scenes: Option<usize>,
    /// Update iterations at validation [default: 8; a resumed run: its own].
    #[arg(long, value_name = "N")]
    pub validate_iters: Option<usize>,
    /// Stop (with a checkpoint) once this many steps are done: one stretch of a longer run.
    #[arg(long)]
    pub stop_at: Option<u64>,
    /// Refuse the run, before its first step, if a step would take more than this many GiB
    /// (the whole process), estimated from one step on one sample (default: what the process
    /// holds plus the memory the system has available).
    #[arg(long, value_name = "GiB")]
    pub max_memory: Option<f64>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

impl TrainCliArgs {
    /// The settings of a new run: the defaults of [`TrainArgs::new`] overridden by the options.
    fn settings(&self) -> Result<TrainArgs, CliError> {
        let mut a = TrainArgs::new(self.preset.as_deref().unwrap_or("tiny"));
        a.data = match (self.data.as_deref().unwrap_or("procedural"), &self.root) {
            ("procedural", None) => DataSpec::Procedural,
            ("procedural", Some(_)) => {
                return Err(CliError::input(
                    "--root is for a dataset, not --data procedural",
                ))
            }
            (name, Some(root)) => DataSpec::Dataset {
                name: name.to_string(),
                root: root.clone(),
            },
            (name, None) => return Err(CliError::input(format!("--data {name} needs --root DIR"))),
        };
        a.steps = self.steps.unwrap_or(a.steps);
        a.batch = self.batch.unwrap_or(a.batch);
        if let Some(c) = &self.crop {
            a.crop = (c[0], c[1]);
        }
        a.iters = self.iters.unwrap_or(a.iters);
        a.lr = self.lr.unwrap_or(a.lr);
        a.seed = self.seed.unwrap_or(a.seed);
        a.training = match &self.training_mode {
            Some(name) => Some(parse_training(name).map_err(CliError::input)?),
            None => None,
        };
        a.reproject = self.reproject.then_some(true);
        a.scenes.background_depth = self.background_depth.unwrap_or(a.scenes.background_depth);
        if let Some(r) = &self.shape_radius {
            a.scenes.shape_radius = (r[0], r[1]);
        }
        if let Some(r) = &self.shape_aspect {
            a.scenes.shape_aspect = (r[0], r[1]);
        }
        a.scenes.supersample = self.supersample.unwrap_or(a.scenes.supersample);
        a.scenes.upscaled = self.upscaled.unwrap_or(a.scenes.upscaled);
        if let Some(r) = &self.noise_contrast {
            a.scenes.noise_contrast = (r[0], r[1]);
        }
        if let Some(r) = &self.scene_disparity {
            a.scenes.disparity = (r[0], r[1]);
        }
        a.init = self.init.clone();
        a.reinit = self.reinit.clone();
        a.freeze = self.freeze.clone();
        a.freeze_statistics = self.freeze_statistics;
        a.context_batch_stats = self.context_batch_stats;
        a.matching_loss = self.matching_loss.unwrap_or(a.matching_loss);
        a.refinement = self.refinement.unwrap_or(a.refinement);
        a.refinement_radius = self.refinement_radius.unwrap_or(a.refinement_radius);
        a.refinement_passes = self.refinement_passes.unwrap_or(a.refinement_passes);
        a.volume_depths = self.volume_depths.clone();
        a.loss_max_disp = self.loss_max_disp;
        a.scenes_follow_depth = self.scenes_follow_depth;
        if a.seed == VALIDATION_SEED {
            return Err(CliError::input(format!(
                "--seed {VALIDATION_SEED} is the validation scenes' seed"
            )));
        }
        a.validate().map_err(CliError::input)?;
        Ok(a)
    }

    /// The run options: those given, else the resumed run's `saved` ones, else the defaults.
    fn run_options(&self, saved: Option<RunOptions>) -> RunOptions {
        let saved = saved.unwrap_or(RunOptions {
            checkpoint_every: 50,
            validate_every: 100,
            validate_iters: 8,
            validate_scenes: 8,
            stop_at: None,
        });
        RunOptions {
            checkpoint_every: self.checkpoint_every.unwrap_or(saved.checkpoint_every),
            validate_every: self.validate_every.unwrap_or(saved.validate_every),
            validate_iters: self.validate_iters.unwrap_or(saved.validate_iters),
            validate_scenes: self.validate_scenes.unwrap_or(saved.validate_scenes),
            stop_at: self.stop_at,
        }
    }

    /// An error if a settings option is given together with `--resume`.
    fn check_no_settings(&self) -> Result<(), CliError> {
        let given = [
            ("--preset", self.preset.is_some()),
            ("--data", self.data.is_some()),
            ("--root", self.root.is_some()),
            ("--steps", self.steps.is_some()),
            ("--batch", self.batch.is_some()),
            ("--crop", self.crop.is_some()),
            ("--iters", self.iters.is_some()),
            ("--lr", self.lr.is_some()),
            ("--seed", self.seed.is_some()),
            ("--training-mode", self.training_mode.is_some()),
            ("--reproject", self.reproject),
            ("--background-depth", self.background_depth.is_some()),
            ("--shape-radius", self.shape_radius.is_some()),
            ("--shape-aspect", self.shape_aspect.is_some()),
            ("--supersample", self.supersample.is_some()),
            ("--upscaled", self.upscaled.is_some()),
            ("--noise-contrast", self.noise_contrast.is_some()),
            ("--scene-disparity", self.scene_disparity.is_some()),
            ("--init", self.init.is_some()),
            ("--reinit", !self.reinit.is_empty()),
            ("--freeze", !self.freeze.is_empty()),
            ("--freeze-statistics", self.freeze_statistics),
            ("--context-batch-stats", self.context_batch_stats),
            ("--matching-loss", self.matching_loss.is_some()),
            ("--refinement", self.refinement.is_some()),
            ("--refinement-radius", self.refinement_radius.is_some()),
            ("--refinement-passes", self.refinement_passes.is_some()),
            ("--volume-depths", !self.volume_depths.is_empty()),
            ("--loss-max-disp", self.loss_max_disp.is_some()),
            ("--scenes-follow-depth", self.scenes_follow_depth),
        ];
        match given.iter().find(|(_, g)| *g) {
            Some((name, _)) => Err(CliError::input(format!(
                "{name}: a resumed run keeps the settings of its checkpoint"
            ))),
            None => Ok(()),
        }
    }
}

fn train_error(e: TrainError) -> CliError {
    match e {
        TrainError::Settings(m) | TrainError::Data(m) => CliError::Input(m),
        other => CliError::Failed(other.to_string()),
    }
}

/// The scenes of training and validation at the run's crop size and scene layout, with the
/// bundled photographs.
fn scene_generator(settings: &TrainArgs) -> Result<SceneGenerator, CliError> {
    let photos = Photos::bundled().map_err(|e| CliError::Failed(e.to_string()))?;
    let params = settings.scenes.params(settings.crop.0, settings.crop.1);
    SceneGenerator::new(params, photos).map_err(|e| CliError::input(e.to_string()))
}

/// One scene generator per depth of `settings.volume_depths`, its disparities the layout's scaled
/// by that depth over `own_depth` (`TrainArgs::scenes_follow_depth`).
fn depth_scaled_generators(
    settings: &TrainArgs,
    own_depth: usize,
) -> Result<Vec<(usize, SceneGenerator)>, CliError> {
    let photos = Photos::bundled().map_err(|e| CliError::Failed(e.to_string()))?;
    let (h, w) = settings.crop;
    let mut generators = Vec::new();
    for &depth in &settings.volume_depths {
        let (lo, hi) = settings.scenes.disparity;
        let ratio = depth as f64 / own_depth as f64;
        let params = SceneParams {
            disparity: (lo * ratio, hi * ratio),
            ..settings.scenes.params(h, w)
        };
        let generator = SceneGenerator::new(params, photos.clone());
        generators.push((
            depth,
            generator.map_err(|e| CliError::input(e.to_string()))?,
        ));
    }
    Ok(generators)
}

/// The Aloe folder: `assets/aloe` below the current folder, else in this source tree.
fn aloe_dir() -> Option<PathBuf> {
    [
        PathBuf::from("assets/aloe"),
        Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/aloe"),
    ]
    .into_iter()
    .find(|d| d.join("aloeGT.png").exists())
}

/// Runs `dmio train`.
pub fn run(args: &TrainCliArgs) -> Result<(), CliError> {
    check_max_memory(args.max_memory)?;
    let (mut trainer, out, options) = match &args.resume {
        Some(dir) => {
            args.check_no_settings()?;
            let state = dir.join("state.safetensors");
            if !state.exists() {
                return Err(CliError::input(format!(
                    "{}: no checkpoint to resume",
                    state.display()
                )));
            }
            let saved = saved_options(&state).map_err(train_error)?;
            let trainer = load_state(&state).map_err(train_error)?;
            (trainer, dir.clone(), args.run_options(saved))
        }
        None => {
            let out = args
                .out
                .clone()
                .expect("clap requires --out without --resume");
            if out.join("state.safetensors").exists() {
                return Err(CliError::input(format!(
                    "{}: already holds a run; use --resume {0}",
                    out.display()
                )));
            }
            let trainer = Trainer::new(args.settings()?).map_err(train_error)?;
            (trainer, out, args.run_options(None))
        }
    };
    let settings = trainer.args.clone();
    let generator = scene_generator(&settings)?;
    let source: Box<dyn BatchSource> = match &settings.data {
        DataSpec::Procedural if settings.scenes_follow_depth => {
            let own_depth = trainer.net.config.max_disp;
            Box::new(DepthScaledSource {
                generators: depth_scaled_generators(&settings, own_depth)?,
                args: settings.clone(),
                own_depth,
            })
        }
        DataSpec::Procedural => Box::new(ProceduralSource {
            generator: scene_generator(&settings)?,
            seed: settings.seed,
            batch: settings.batch,
        }),
        DataSpec::Dataset { name, root } => Box::new(
            DatasetSource::open(name, root, settings.crop, settings.seed, settings.batch)
                .map_err(train_error)?,
        ),
    };
    if trainer.steps_done() < settings.steps {
        let next = source.batch(trainer.steps_done()).map_err(train_error)?;
        let resumed = args.resume.is_some();
        if let Some(line) = check_training_memory(&trainer, &next, args.max_memory, resumed)? {
            eprintln!("{line}");
        }
    }
    // Created only now, so that a run refused above leaves nothing behind.
    std::fs::create_dir_all(&out)
        .map_err(|e| CliError::input(format!("{}: cannot create: {e}", out.display())))?;
    let mut validation: Vec<ValidationSet> = Vec::new();
    if options.validate_every > 0 {
        validation.push(procedural_set(&generator, options.validate_scenes));
        if let Some(dir) = aloe_dir() {
            validation.push(aloe_set(&dir, 4).map_err(train_error)?);
        }
    }
    let interrupt = Arc::new(AtomicBool::new(false));
    let flag = interrupt.clone();
    // A second handler cannot be installed in one process (tests call `run` more than once);
    // the first one keeps working for the flag it was given, so that case is not an error.
    let _ = ctrlc::set_handler(move || flag.store(true, Ordering::SeqCst));
    let bar = progress_bar(&trainer, args.quiet);
    let outcome = run_loop(
        &mut trainer,
        source.as_ref(),
        &validation,
        &out,
        &options,
        &interrupt,
        &mut |event| report(&bar, event),
    );
    bar.finish_and_clear();
    let outcome = outcome.map_err(train_error)?;
    let done = trainer.steps_done();
    let what = match outcome {
        Outcome::Finished => "finished",
        Outcome::Paused => "paused (--stop-at)",
        Outcome::Interrupted => "interrupted",
    };
    eprintln!(
        "train: {what} after {done} of {} steps; checkpoint in {}; peak memory {:.1} MiB",
        settings.steps,
        out.display(),
        peak_memory_mib()
    );
    Ok(())
}

fn progress_bar(trainer: &Trainer, quiet: bool) -> ProgressBar {
    if quiet {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::new(trainer.args.steps);
    bar.set_style(
        ProgressStyle::with_template(
            "{bar:30} {pos}/{len} {msg} {per_sec} [{elapsed_precise} < {eta_precise}]",
        )
        .expect("a valid template"),
    );
    bar.set_position(trainer.steps_done());
    bar
}

fn report(bar: &ProgressBar, event: Event) {
    match event {
        Event::Step(s, _) => {
            bar.set_message(format!(
                "loss {:.3} EPE {:.3} lr {:.2e}",
                s.loss, s.epe, s.lr
            ));
            bar.set_position(s.step + 1);
        }
        Event::Validation(v) => bar.println(format!(
            "step {:>6}  {:<12} EPE {:.3}  bad-2 {:.2} %",
            v.step, v.set, v.epe, v.bad2
        )),
        Event::Checkpoint(_) => {}
    }
}
