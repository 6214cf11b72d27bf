//! One optimiser step of the network: the training forward, the loss of spec §17, gradient
//! clipping, AdamW and the one-cycle schedule (spec §18.1).

use super::args::TrainArgs;
use super::source::Batch;
use super::TrainError;
use crate::autograd::{zero_grad, Tape};
use crate::dmio::bridge::training_times;
use crate::dmio::config::{Config, TrainingMode, UpdateRule};
use crate::dmio::loss::{matching_loss, refinement_loss, total_loss_filled, valid_mask};
use crate::dmio::model::Dmio;
use crate::dmio::refinement;
use crate::layers::checkpoint::load_state_dict;
use crate::layers::optim::{clip_grad_norm, AdamW, AdamWConfig};
use crate::layers::schedule::OneCycle;
use crate::layers::{Entry, Module, StateDict};
use crate::tensor::random::{derive_seed, rng};
use crate::tensor::Tensor;
use std::path::Path;

/// The stream of the bridge times `t_k` (spec §15.3), one generator per step.
const TIMES_STREAM: u64 = 0x7431;

/// What one step measured.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepStats {
    /// The step's index (0-based: the first step is 0).
    pub step: u64,
    /// The total loss of spec §17.5 (with the matching loss, if the run adds it).
    pub loss: f64,
    /// End-point error of the last full-resolution prediction over the valid pixels.
    pub epe: f64,
    /// The learning rate of the one-cycle schedule for this step.
    pub lr: f64,
    /// The global gradient norm before clipping.
    pub grad_norm: f64,
}

/// The network, its optimiser and the position in the run.
pub struct Trainer {
    /// The network being trained.
    pub net: Dmio<f32>,
    /// The run's settings.
    pub args: TrainArgs,
    pub(super) optimizer: AdamW<f32>,
    schedule: OneCycle,
    /// Optimiser steps done so far.
    pub(super) step: u64,
}

impl Trainer {
    /// A fresh run: weights initialised from `args.seed`, or read from `args.init`.
    pub fn new(args: TrainArgs) -> Result<Self, TrainError> {
        args.validate().map_err(TrainError::Settings)?;
        let mut config =
            Config::preset(&args.preset).map_err(|e| TrainError::Settings(e.to_string()))?;
        config.train_iters = args.iters;
        if let Some(mode) = args.training {
            if config.update != UpdateRule::Bridge && mode == TrainingMode::TeacherForced {
                return Err(TrainError::Settings(format!(
                    "--training-mode teacher-forced: preset {} has no bridge to force",
                    args.preset
                )));
            }
            config.training = mode;
        }
        config.reproject = args.reproject.unwrap_or(config.reproject);
        config.refinement = args.refinement;
        config.refinement_radius = args.refinement_radius;
        config.refinement_passes = args.refinement_passes;
        let net = match &args.init {
            Some(path) => {
                let net = initial_weights(path, &config, args.seed)?;
                redraw(&net, &args.reinit, args.seed)?;
                net
            }
            None => Dmio::new(config, args.seed),
        };
        check_modules(&net, &args.freeze, "--freeze")?;
        Ok(Self::resume(net, args, 0))
    }

    /// A run at step `step` with the given weights (the optimiser state is restored separately).
    pub(super) fn resume(net: Dmio<f32>, args: TrainArgs, step: u64) -> Self {
        // A frozen parameter enters the tape as a constant: the frozen part of the network is
        // neither recorded nor differentiated, and the trained part's gradients are the same.
        let (trained, frozen): (Vec<_>, Vec<_>) = net
            .parameters()
            .into_iter()
            .partition(|p| !inside(p.name(), &args.freeze));
        frozen.iter().for_each(|p| p.set_requires_grad(false));
        let optimizer = AdamW::new(trained, AdamWConfig::default());
        let schedule = OneCycle {
            max_lr: args.lr,
            ..OneCycle::igev(args.steps)
        };
        let trainer = Self {
            net,
            args,
            optimizer,
            schedule,
            step,
        };
        trainer.training_mode();
        trainer
    }

    /// Puts the network in its mode for training steps: BatchNorms in training mode, then the
    /// 2-D ones frozen (IGEV's `freeze_bn`, spec §18.4) except, with `context_batch_stats`, the
    /// context network's; with `freeze_statistics`, those of the `freeze` modules frozen too.
    pub(super) fn training_mode(&self) {
        self.net.set_training(true);
        self.net.freeze_batch_norms_2d();
        if self.args.context_batch_stats {
            self.net.context.cnet.set_training(true);
        }
        if self.args.freeze_statistics {
            // A BatchNorm's mode switch is visited right after its tensors (`layers::norm`), so
            // it belongs to the module of the name before it.
            let mut last = String::new();
            self.net.visit(&mut |entry| match entry {
                Entry::Param(p) => last = p.name().to_string(),
                Entry::Buffer(b) => last = b.name().to_string(),
                Entry::Mode(m) if inside(&last, &self.args.freeze) => m.set(false),
                _ => {}
            });
        }
    }

    /// One step of this run's settings at this run's step, taken by a network of its config
    /// drawn afresh, on the first sample of `batch`; this trainer is left as it was. The memory
    /// such a step takes is what one sample of this run's steps takes (the check of
    /// `cli::memory::check_training_memory`).
    /// With `volume_depths`, the probe builds the deepest of them.
    pub fn probe_step(&self, batch: &Batch) -> Result<StepStats, TrainError> {
        let net = Dmio::new(self.net.config.clone(), self.args.seed);
        let deepest = self.args.volume_depths.iter().max();
        let args = TrainArgs {
            volume_depths: deepest.into_iter().copied().collect(),
            ..self.args.clone()
        };
        let mut probe = Self::resume(net, args, self.step);
        probe.step(&batch.first_sample())
    }

    /// The depth (full-resolution pixels) of step `step`'s cost volume: one of `volume_depths`,
    /// drawn from the seed and the step, or the config's `max_disp` if there are none.
    pub fn volume_depth(&self, step: u64) -> usize {
        self.args.volume_depth(self.net.config.max_disp, step)
    }

    /// Optimiser steps done so far.
    pub fn steps_done(&self) -> u64 {
        self.step
    }

    /// One optimiser step on `batch`. A loss or gradient that is not finite stops with an error
    /// naming the step, before any weight changes.
    pub fn step(&mut self, batch: &Batch) -> Result<StepStats, TrainError> {
        let (step, iters) = (self.step, self.args.iters);
        let size = batch.left.shape()[0];
        let times: Vec<Vec<f64>> = match self.net.config.update {
            UpdateRule::Bridge => {
                let mut r = rng(derive_seed(self.args.seed, &[TIMES_STREAM, step]));
                (0..iters)
                    .map(|k| training_times(k, iters, size, &mut r))
                    .collect()
            }
            _ => Vec::new(),
        };
        // Sparse data: the bridge target and the SSIM term use the filled ground truth (§18.6).
        let target = match &batch.filled {
            Some((gt, valid)) => (gt, valid),
            None => (&batch.disparity, &batch.valid),
        };
        let tape = Tape::new();
        let (l, r) = (&batch.left, &batch.right);
        // Only the forward reads the volume's depth; the loss keeps the config's `max_disp`
        // unless the run sets its own (`loss_max_disp`) or its scenes follow the depth.
        let out = self.net.with_volume_depth(self.volume_depth(step), || {
            self.net
                .train_forward(&tape, l, r, target.0, target.1, iters, &times)
        });
        let max_disp = self.args.loss_depth(self.net.config.max_disp, step);
        let (gt, valid) = (&batch.disparity, &batch.valid);
        let mut loss =
            total_loss_filled(&out.d0_full, &out.disp_full, gt, valid, target, max_disp).total;
        if self.args.matching_loss > 0.0 {
            // The matching loss compares the volume's levels: the config's depth.
            let levels = self.net.config.max_disp;
            let correlation = out.encoded.geometry.correlation();
            let matching = matching_loss(correlation, gt, valid, levels);
            loss = loss.add(&matching.mul_scalar(self.args.matching_loss as f32));
        }
        if let Some(refined) = &out.refined {
            loss = loss.add(&refinement_loss(refined, gt, valid, max_disp));
        }
        let value = loss.value().item() as f64;
        let last = match &out.refined {
            Some(refined) => refined,
            None => out.disp_full.last().expect("at least one iteration"),
        };
        let epe = end_point_error(last.value(), &batch.disparity, &batch.valid, max_disp);
        let params = self.optimizer.params().to_vec();
        if !value.is_finite() {
            return Err(TrainError::NotFinite { step, what: "loss" });
        }
        if !loss.requires_grad() {
            return Err(TrainError::Settings(
                "--freeze: every module is frozen, so nothing would train".into(),
            ));
        }
        loss.backward();
        drop(out);
        let grad_norm = clip_grad_norm(&params, self.args.clip);
        if !grad_norm.is_finite() {
            zero_grad(&params);
            return Err(TrainError::NotFinite {
                step,
                what: "gradient",
            });
        }
        let lr = self.schedule.lr(step);
        self.optimizer.step(lr);
        zero_grad(&params);
        self.step += 1;
        Ok(StepStats {
            step,
            loss: value,
            epe,
            lr,
            grad_norm,
        })
    }
}

/// The weights of a fine-tuning stage: the model file at `path`, whose config must be `config`
/// (the one the run's settings give), so that the stage trains the network it says it trains.
/// Two differences are allowed: a refinement that the file lacks or has narrower, drawn from
/// `seed` (as a seeded run draws it) while the file's weights fill the rest (a narrower
/// refinement its first channels, so that the network computes what the file's did:
/// [`refinement::widened`]), and the refinement's window and passes (`refinement_radius`,
/// `refinement_passes`), which no weight depends on: the run's are used.
fn initial_weights(path: &Path, config: &Config, seed: u64) -> Result<Dmio<f32>, TrainError> {
    let shown = path.display();
    let mut net = Dmio::<f32>::load(path, None)
        .map_err(|e| TrainError::Settings(format!("--init: {}", e.0)))?;
    net.config.refinement_radius = config.refinement_radius;
    net.config.refinement_passes = config.refinement_passes;
    let grows_refinement = net.config.refinement < config.refinement;
    let file_refinement = Config {
        refinement: net.config.refinement,
        ..config.clone()
    };
    let expected = if grows_refinement {
        &file_refinement
    } else {
        config
    };
    if &net.config != expected {
        return Err(TrainError::Settings(format!(
            "--init {shown}: its network config differs from the one the settings give \
             (preset, --iters, --training-mode, --reproject, --refinement)"
        )));
    }
    if !grows_refinement {
        return Ok(net);
    }
    let refined = Dmio::new(config.clone(), seed);
    let mut state = refined.state_dict();
    for (name, tensor) in net.state_dict() {
        let value = match name.starts_with("refinement.") {
            true => refinement::widened(&tensor, &state[&name]).map_err(TrainError::Settings)?,
            false => tensor,
        };
        state.insert(name, value);
    }
    load_state_dict(&refined, &state).map_err(|e| TrainError::Settings(e.0))?;
    Ok(refined)
}

/// Draws the parameters and buffers of the top-level modules `modules` of `net` (state_dict
/// prefixes) afresh, as a seeded run with `seed` initialises them; the rest stay. An unknown
/// module name is refused.
fn redraw(net: &Dmio<f32>, modules: &[String], seed: u64) -> Result<(), TrainError> {
    if modules.is_empty() {
        return Ok(());
    }
    check_modules(net, modules, "--reinit")?;
    let fresh: StateDict<f32> = Dmio::new(net.config.clone(), seed)
        .state_dict()
        .into_iter()
        .filter(|(name, _)| inside(name, modules))
        .collect();
    net.visit(&mut |entry| match entry {
        Entry::Param(p) if inside(p.name(), modules) => p.set_value(fresh[p.name()].clone()),
        Entry::Buffer(b) if inside(b.name(), modules) => b.set_value(fresh[b.name()].clone()),
        _ => {}
    });
    Ok(())
}

/// True if the state_dict name `name` lies in one of the top-level modules `modules`.
fn inside(name: &str, modules: &[String]) -> bool {
    modules.iter().any(|m| {
        name.strip_prefix(m.as_str())
            .is_some_and(|r| r.starts_with('.'))
    })
}

/// Refuses a module name (of the option `flag`) under which `net` has no parameter or buffer.
fn check_modules(net: &Dmio<f32>, modules: &[String], flag: &str) -> Result<(), TrainError> {
    let names: Vec<String> = net.state_dict().into_keys().collect();
    match modules
        .iter()
        .find(|&m| !names.iter().any(|n| inside(n, std::slice::from_ref(m))))
    {
        Some(m) => Err(TrainError::Settings(format!(
            "{flag} {m}: the network has no module of that name (e.g. update_block, cnet, \
             context_zqr_convs, feature)"
        ))),
        None => Ok(()),
    }
}

/// Mean `|pred − gt|` over the pixels that count in the loss (spec §17.1); 0 when none do.
pub fn end_point_error(
    pred: &Tensor<f32>,
    gt: &Tensor<f32>,
    valid: &Tensor<f32>,
    max_disp: usize,
) -> f64 {
    let mask = valid_mask(gt, valid, max_disp);
    let (mut sum, mut count) = (0.0f64, 0usize);
    for ((&p, &g), &m) in pred.data().iter().zip(gt.data()).zip(mask.data()) {
        if m > 0.5 {
            sum += (p as f64 - g as f64).abs();
            count += 1;
        }
    }
    if count == 0 {
        0.0
    } else {
        sum / count as f64
    }
}
