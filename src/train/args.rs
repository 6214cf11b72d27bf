//! What defines a training run: every setting that reaches the numbers, kept with each checkpoint
//! so that a resumed run continues the same run.

use crate::data::texture::TextureParams;
use crate::data::SceneParams;
use crate::dmio::config::TrainingMode;
use crate::dmio::refinement::{DEFAULT_CANDIDATE_RADIUS, DEFAULT_PASSES, MAX_PASSES};
use crate::tensor::random::{derive_seed, rng};
use rand::Rng;
use serde_json::{json, Value};
use std::path::PathBuf;

/// Where the training pairs come from.
#[derive(Clone, Debug, PartialEq)]
pub enum DataSpec {
    /// The endless stream of procedural scenes (`crate::data`), a pure function of the seed.
    Procedural,
    /// A dataset in its official layout under `root` (spec §18.2): `sceneflow`, `kitti` (2012 and
    /// 2015 training pairs) or `middlebury`.
    Dataset {
        /// The dataset: `sceneflow`, `kitti` or `middlebury`.
        name: String,
        /// The folder holding the dataset's official layout.
        root: PathBuf,
    },
}

/// The settings of a training run.
#[derive(Clone, Debug, PartialEq)]
pub struct TrainArgs {
    /// Network preset (`igev`, `dmio`, `tiny`).
    pub preset: String,
    /// Where the training pairs come from (default: the procedural scenes).
    pub data: DataSpec,
    /// Total optimiser steps of the run (fixes the one-cycle schedule, spec §18.1).
    pub steps: u64,
    /// Pairs per optimiser step (default 4).
    pub batch: usize,
    /// Training crop `(height, width)`; both multiples of 32.
    pub crop: (usize, usize),
    /// Update iterations per training forward.
    pub iters: usize,
    /// Maximum learning rate of the one-cycle schedule.
    pub lr: f64,
    /// Seeds the weights, the data stream and the bridge times.
    pub seed: u64,
    /// Global gradient-norm clip (IGEV: 1.0).
    pub clip: f64,
    /// What each training iteration is fed (spec A4); `None`: the preset's.
    pub training: Option<TrainingMode>,
    /// Spec §15.4's re-projection at inference (and validation); `None`: the preset's.
    pub reproject: Option<bool>,
    /// How near and how large the surfaces of the procedural scenes are (training and the
    /// procedural validation scenes; unused for a dataset).
    pub scenes: SceneLayout,
    /// Weights (a `dmio` model file) the network starts from instead of the seeded
    /// initialisation: a fine-tuning stage after another run. Their config must be the one the
    /// settings give. Kept with the run for the record; a resumed run reads its own weights.
    pub init: Option<PathBuf>,
    /// Top-level modules of the network (state_dict prefixes such as `update_block`) whose
    /// parameters and buffers are drawn afresh from `seed` after reading `init`: a stage that
    /// keeps what the earlier run learned elsewhere but restarts these. Needs `init`.
    pub reinit: Vec<String>,
    /// Top-level modules whose parameters the optimiser leaves as they are (a stage that trains
    /// the rest on top of them, e.g. the update block on a fixed encoder). Their BatchNorm running
    /// statistics, if in training mode, still move.
    pub freeze: Vec<String>,
    /// The BatchNorms of the `freeze` modules keep their running statistics and normalise with
    /// them (evaluation mode) in training steps too, so that the frozen part computes in
    /// training what it computes at inference (IGEV's `freeze_bn` does this for the 2-D ones
    /// only).
    pub freeze_statistics: bool,
    /// The context network's (`cnet`'s) BatchNorms normalise with batch statistics (and update
    /// their running statistics) during training instead of staying frozen at their running
    /// statistics as IGEV's `freeze_bn` leaves every 2-D BatchNorm (spec §18.4): a departure
    /// from IGEV, for a network whose running statistics are still those of its initialisation.
    pub context_batch_stats: bool,
    /// Weight of the matching loss (`dmio::loss::matching_loss`) added to the loss of spec §17:
    /// a departure from the paper that asks the matching descriptors to match on their own;
    /// 0 (the default) leaves it out.
    pub matching_loss: f64,
    /// Width of the network's full-resolution refinement (`Config::refinement`; not the paper's);
    /// 0, the default, leaves it out. With `init` from a network without one, it is drawn from
    /// `seed` and the file's weights fill the rest.
    pub refinement: usize,
    /// Half-width of the refinement's candidate window (`Config::refinement_radius`; default 4).
    /// With `init`, it may differ from the file's: the weights do not depend on it.
    pub refinement_radius: usize,
    /// Refinement passes (`Config::refinement_passes`; default 1), each on the previous one's
    /// answer. With `init`, it may differ from the file's: the weights do not depend on it.
    pub refinement_passes: usize,
    /// Depths of the cost volume in training steps (full-resolution pixels, positive multiples
    /// of 32), one drawn per step from the seed (not the paper's): a network that meets empty
    /// levels beyond the scene's disparities in training can be run with a deeper volume than
    /// its own (`dmio infer --max-disp`). Empty, the default: the config's `max_disp` in every
    /// step. The saved network, its validation and the loss keep the config's `max_disp`.
    pub volume_depths: Vec<usize>,
    /// The disparity below which the loss and the training EPE count a pixel, also SSIM's data
    /// range (spec §17; not the paper's when set): with scenes whose disparities go beyond the
    /// config's `max_disp` (`SceneLayout::disparity`), the loss can ask for them. `None`, the
    /// default: the config's `max_disp`, IGEV's rule. Validation runs at the config's depth and
    /// counts every valid pixel, as `dmio eval` does.
    pub loss_max_disp: Option<usize>,
    /// With `volume_depths`, each step's procedural scenes follow its volume's depth `D` (not
    /// the paper's): their disparity range is the layout's times `D / max_disp`, and so is the
    /// loss's bound (`loss_max_disp`, or the config's `max_disp`), so that deeper volumes come
    /// with deeper scenes in the same proportion while the steps at the config's depth see the
    /// layout's own scenes. The validation keeps the layout's scenes.
    pub scenes_follow_depth: bool,
}

/// The stream of the cost volume's depth in each step (`TrainArgs::volume_depths`).
const DEPTH_STREAM: u64 = 0xD3E9;

/// The deepest cost volume a training step may build (full-resolution pixels).
pub const MAX_VOLUME_DEPTH: usize = 512;

/// The settings of the procedural scenes that a run may change (the rest are the defaults of
/// [`SceneParams`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SceneLayout {
    /// [`SceneParams::background_depth`]: the background's centre disparity lies in this lowest
    /// fraction of the disparity range (1: anywhere, near surfaces filling the view included).
    pub background_depth: f64,
    /// [`SceneParams::shape_radius`]: shape radii as fractions of the crop height.
    pub shape_radius: (f64, f64),
    /// [`SceneParams::shape_aspect`]: short side over long side of the shapes.
    pub shape_aspect: (f64, f64),
    /// [`SceneParams::supersample`]: colour sub-samples per pixel along each axis.
    pub supersample: usize,
    /// [`SceneParams::upscaled`]: each view reduced this many times and enlarged back, as
    /// `dmio infer --upscale` shows a photograph that many times smaller.
    pub upscaled: usize,
    /// [`TextureParams::noise_contrast`]: how far a noise texture's colours span between its two
    /// random colours (0: a uniform surface, textureless like a leaf or a painted wall).
    pub noise_contrast: (f64, f64),
    /// [`SceneParams::disparity`]: every ground-truth disparity lies in this range (pixels).
    pub disparity: (f64, f64),
}

impl Default for SceneLayout {
    fn default() -> Self {
        let p = SceneParams::default();
        Self {
            background_depth: p.background_depth,
            shape_radius: p.shape_radius,
            shape_aspect: p.shape_aspect,
            supersample: p.supersample,
            upscaled: p.upscaled,
            noise_contrast: p.texture.noise_contrast,
            disparity: p.disparity,
        }
    }
}

impl SceneLayout {
    /// The scene parameters of a `height × width` crop with this layout.
    pub fn params(&self, height: usize, width: usize) -> SceneParams {
        SceneParams {
            height,
            width,
            background_depth: self.background_depth,
            shape_radius: self.shape_radius,
            shape_aspect: self.shape_aspect,
            supersample: self.supersample,
            upscaled: self.upscaled,
            disparity: self.disparity,
            texture: TextureParams {
                noise_contrast: self.noise_contrast,
                ..TextureParams::default()
            },
            ..SceneParams::default()
        }
    }
}

impl TrainArgs {
    /// IGEV's recipe (spec §18.1) for `preset` on procedural scenes, at a crop and batch that fit
    /// two cores.
    pub fn new(preset: &str) -> Self {
        Self {
            preset: preset.to_string(),
            data: DataSpec::Procedural,
            steps: 1000,
            batch: 4,
            crop: (128, 256),
            iters: 8,
            lr: 2e-4,
            seed: 0,
            clip: 1.0,
            training: None,
            reproject: None,
            scenes: SceneLayout::default(),
            init: None,
            reinit: Vec::new(),
            freeze: Vec::new(),
            freeze_statistics: false,
            context_batch_stats: false,
            matching_loss: 0.0,
            refinement: 0,
            refinement_radius: DEFAULT_CANDIDATE_RADIUS,
            refinement_passes: DEFAULT_PASSES,
            volume_depths: Vec::new(),
            loss_max_disp: None,
            scenes_follow_depth: false,
        }
    }

    /// The depth (full-resolution pixels) of step `step`'s cost volume: one of `volume_depths`,
    /// drawn from the seed and the step, or `own` (the config's `max_disp`) if there are none.
    pub fn volume_depth(&self, own: usize, step: u64) -> usize {
        let depths = &self.volume_depths;
        match depths.len() {
            0 => own,
            n => depths[rng(derive_seed(self.seed, &[DEPTH_STREAM, step])).gen_range(0..n)],
        }
    }

    /// `D / own` for step `step` with `scenes_follow_depth` (`D` its volume's depth), else 1.
    fn depth_ratio(&self, own: usize, step: u64) -> f64 {
        match self.scenes_follow_depth {
            true => self.volume_depth(own, step) as f64 / own as f64,
            false => 1.0,
        }
    }

    /// The disparity below which step `step`'s loss counts a pixel (also SSIM's data range):
    /// `loss_max_disp` or `own`, scaled with `scenes_follow_depth`.
    pub fn loss_depth(&self, own: usize, step: u64) -> usize {
        let base = self.loss_max_disp.unwrap_or(own);
        (base as f64 * self.depth_ratio(own, step)).round() as usize
    }

    /// A problem with the settings, naming the setting.
    pub fn validate(&self) -> Result<(), String> {
        let (h, w) = self.crop;
        if h == 0 || w == 0 || h % 32 != 0 || w % 32 != 0 {
            return Err(format!(
                "--crop {h} {w}: both sides must be positive multiples of 32"
            ));
        }
        if self.steps == 0 || self.batch == 0 {
            return Err("--steps and --batch must be at least 1".into());
        }
        if !(1..=32).contains(&self.iters) {
            return Err(format!("--iters {}: must be 1 to 32", self.iters));
        }
        if !(self.lr.is_finite() && self.lr > 0.0) {
            return Err(format!("--lr {}: must be a positive number", self.lr));
        }
        let depth = self.scenes.background_depth;
        if !(0.0..=1.0).contains(&depth) {
            return Err(format!("--background-depth {depth}: must lie in [0, 1]"));
        }
        if self.freeze_statistics && self.freeze.is_empty() {
            return Err(
                "--freeze-statistics: needs --freeze (the modules whose statistics stay)".into(),
            );
        }
        if !self.reinit.is_empty() && self.init.is_none() {
            return Err("--reinit: needs --init (a seeded run is drawn afresh already)".into());
        }
        let (lo, hi) = self.scenes.shape_radius;
        if !(lo.is_finite() && hi.is_finite() && 0.0 < lo && lo <= hi) {
            return Err(format!(
                "--shape-radius {lo} {hi}: must be a range 0 < LO <= HI"
            ));
        }
        let (lo, hi) = self.scenes.shape_aspect;
        if !(lo > 0.0 && lo <= hi && hi <= 1.0) {
            return Err(format!(
                "--shape-aspect {lo} {hi}: must be a range 0 < LO <= HI <= 1"
            ));
        }
        let (lo, hi) = self.scenes.noise_contrast;
        if !(0.0 <= lo && lo <= hi && hi <= 1.0) {
            return Err(format!(
                "--noise-contrast {lo} {hi}: must be a range 0 <= LO <= HI <= 1"
            ));
        }
        let supersample = self.scenes.supersample;
        if !(1..=4).contains(&supersample) {
            return Err(format!("--supersample {supersample}: must be 1 to 4"));
        }
        let upscaled = self.scenes.upscaled;
        let (h, w) = self.crop;
        if !(1..=4).contains(&upscaled)
            || !h.is_multiple_of(upscaled)
            || !w.is_multiple_of(upscaled)
        {
            return Err(format!(
                "--upscaled {upscaled}: must be 1 to 4 and divide the crop {h}x{w}"
            ));
        }
        let weight = self.matching_loss;
        if !(weight.is_finite() && weight >= 0.0) {
            return Err(format!(
                "--matching-loss {weight}: must be a number of at least 0"
            ));
        }
        if !(1..=32).contains(&self.refinement_radius) {
            return Err(format!(
                "--refinement-radius {}: must be 1 to 32",
                self.refinement_radius
            ));
        }
        if self.refinement == 0 && self.refinement_radius != DEFAULT_CANDIDATE_RADIUS {
            return Err("--refinement-radius: needs --refinement (the network it widens)".into());
        }
        if !(1..=MAX_PASSES).contains(&self.refinement_passes) {
            return Err(format!(
                "--refinement-passes {}: must be 1 to {MAX_PASSES}",
                self.refinement_passes
            ));
        }
        if self.refinement == 0 && self.refinement_passes != DEFAULT_PASSES {
            return Err("--refinement-passes: needs --refinement (the network it repeats)".into());
        }
        let bad_depth = |&m: &usize| m == 0 || !m.is_multiple_of(32) || m > MAX_VOLUME_DEPTH;
        if let Some(m) = self.volume_depths.iter().copied().find(bad_depth) {
            return Err(format!(
                "--volume-depths {m}: each must be a positive multiple of 32, at most {MAX_VOLUME_DEPTH}"
            ));
        }
        if let Some(m) = self
            .loss_max_disp
            .filter(|m| !(1..=MAX_VOLUME_DEPTH).contains(m))
        {
            return Err(format!(
                "--loss-max-disp {m}: must be 1 to {MAX_VOLUME_DEPTH}"
            ));
        }
        if self.scenes_follow_depth && self.volume_depths.is_empty() {
            return Err(
                "--scenes-follow-depth: needs --volume-depths (the depths to follow)".into(),
            );
        }
        if self.scenes_follow_depth && self.data != DataSpec::Procedural {
            return Err(
                "--scenes-follow-depth: only procedural scenes can follow the depth".into(),
            );
        }
        let (lo, hi) = self.scenes.disparity;
        if !(lo.is_finite() && 0.0 < lo && lo < hi && hi < MAX_VOLUME_DEPTH as f64) {
            return Err(format!(
                "--scene-disparity {lo} {hi}: must be a range 0 < LO < HI < {MAX_VOLUME_DEPTH}"
            ));
        }
        Ok(())
    }

    /// The settings as JSON (floats print their shortest exact representation, so they read back
    /// bit for bit).
    pub fn to_json(&self) -> Value {
        let data = match &self.data {
            DataSpec::Procedural => json!({ "kind": "procedural" }),
            DataSpec::Dataset { name, root } => {
                json!({ "kind": name, "root": root.display().to_string() })
            }
        };
        json!({
            "preset": self.preset,
            "data": data,
            "steps": self.steps,
            "batch": self.batch,
            "crop": [self.crop.0, self.crop.1],
            "iters": self.iters,
            "lr": self.lr,
            "seed": self.seed,
            "clip": self.clip,
            "training": self.training.map(training_name),
            "reproject": self.reproject,
            "scenes": {
                "background_depth": self.scenes.background_depth,
                "shape_radius": [self.scenes.shape_radius.0, self.scenes.shape_radius.1],
                "shape_aspect": [self.scenes.shape_aspect.0, self.scenes.shape_aspect.1],
                "supersample": self.scenes.supersample,
                "upscaled": self.scenes.upscaled,
                "noise_contrast": [self.scenes.noise_contrast.0, self.scenes.noise_contrast.1],
                "disparity": [self.scenes.disparity.0, self.scenes.disparity.1],
            },
            "init": self.init.as_ref().map(|p| p.display().to_string()),
            "reinit": self.reinit,
            "freeze": self.freeze,
            "freeze_statistics": self.freeze_statistics,
            "context_batch_stats": self.context_batch_stats,
            "matching_loss": self.matching_loss,
            "refinement": self.refinement,
            "refinement_radius": self.refinement_radius,
            "refinement_passes": self.refinement_passes,
            "volume_depths": self.volume_depths,
            "loss_max_disp": self.loss_max_disp,
            "scenes_follow_depth": self.scenes_follow_depth,
        })
    }

    /// Reads settings written by [`TrainArgs::to_json`]; the error names the missing or bad field.
    pub fn from_json(value: &Value) -> Result<Self, String> {
        let field = |name: &str| {
            value
                .get(name)
                .ok_or(format!("training settings: no `{name}`"))
        };
        let uint = |name: &str| {
            field(name)?.as_u64().ok_or(format!(
                "training settings: `{name}` is not an unsigned integer"
            ))
        };
        let float = |name: &str| {
            field(name)?
                .as_f64()
                .ok_or(format!("training settings: `{name}` is not a number"))
        };
        let data = field("data")?;
        let kind = data["kind"]
            .as_str()
            .ok_or("training settings: bad `data`")?;
        let data = match kind {
            "procedural" => DataSpec::Procedural,
            name => DataSpec::Dataset {
                name: name.to_string(),
                root: PathBuf::from(data["root"].as_str().ok_or("training settings: no root")?),
            },
        };
        let crop = field("crop")?
            .as_array()
            .filter(|c| c.len() == 2)
            .and_then(|c| Some((c[0].as_u64()? as usize, c[1].as_u64()? as usize)))
            .ok_or("training settings: `crop` is not two integers")?;
        let preset = field("preset")?
            .as_str()
            .ok_or("training settings: `preset` is not a string")?;
        Ok(Self {
            preset: preset.to_string(),
            data,
            steps: uint("steps")?,
            batch: uint("batch")? as usize,
            crop,
            iters: uint("iters")? as usize,
            lr: float("lr")?,
            seed: uint("seed")?,
            clip: float("clip")?,
            // Both are optional: checkpoints written before they existed have neither.
            training: match value.get("training").and_then(Value::as_str) {
                Some(name) => Some(parse_training(name)?),
                None => None,
            },
            reproject: value.get("reproject").and_then(Value::as_bool),
            // Also optional (older checkpoints): the default scenes, a seeded start.
            scenes: match value.get("scenes") {
                Some(scenes) => scene_layout(scenes)?,
                None => SceneLayout::default(),
            },
            init: value.get("init").and_then(Value::as_str).map(PathBuf::from),
            // Optional too: none in checkpoints written before it existed.
            reinit: match value.get("reinit") {
                Some(names) => string_list(names, "reinit")?,
                None => Vec::new(),
            },
            freeze: match value.get("freeze") {
                Some(names) => string_list(names, "freeze")?,
                None => Vec::new(),
            },
            freeze_statistics: match value.get("freeze_statistics") {
                Some(v) => v
                    .as_bool()
                    .ok_or("training settings: `freeze_statistics` is not a boolean")?,
                None => false,
            },
            context_batch_stats: match value.get("context_batch_stats") {
                Some(v) => v
                    .as_bool()
                    .ok_or("training settings: `context_batch_stats` is not a boolean")?,
                None => false,
            },
            matching_loss: match value.get("matching_loss") {
                Some(v) => v
                    .as_f64()
                    .ok_or("training settings: `matching_loss` is not a number")?,
                None => 0.0,
            },
            refinement: match value.get("refinement") {
                Some(v) => v
                    .as_u64()
                    .ok_or("training settings: `refinement` is not an unsigned integer")?
                    as usize,
                None => 0,
            },
            refinement_radius: match value.get("refinement_radius") {
                Some(v) => v
                    .as_u64()
                    .ok_or("training settings: `refinement_radius` is not an unsigned integer")?
                    as usize,
                None => DEFAULT_CANDIDATE_RADIUS,
            },
            refinement_passes: match value.get("refinement_passes") {
                Some(v) => v
                    .as_u64()
                    .ok_or("training settings: `refinement_passes` is not an unsigned integer")?
                    as usize,
                None => DEFAULT_PASSES,
            },
            volume_depths: match value.get("volume_depths") {
                Some(v) => v
                    .as_array()
                    .and_then(|depths| {
                        depths
                            .iter()
                            .map(|m| m.as_u64().map(|m| m as usize))
                            .collect()
                    })
                    .ok_or(
                        "training settings: `volume_depths` is not a list of unsigned integers",
                    )?,
                None => Vec::new(),
            },
            // Optional, and `null` when not set.
            loss_max_disp: match value.get("loss_max_disp") {
                None | Some(Value::Null) => None,
                Some(v) => Some(
                    v.as_u64()
                        .ok_or("training settings: `loss_max_disp` is not an unsigned integer")?
                        as usize,
                ),
            },
            scenes_follow_depth: match value.get("scenes_follow_depth") {
                Some(v) => v
                    .as_bool()
                    .ok_or("training settings: `scenes_follow_depth` is not a boolean")?,
                None => false,
            },
        })
    }
}

/// A JSON array of strings, as the setting `name`.
fn string_list(value: &Value, name: &str) -> Result<Vec<String>, String> {
    let bad = || format!("training settings: `{name}` is not a list of strings");
    let items = value.as_array().ok_or_else(bad)?;
    items
        .iter()
        .map(|v| v.as_str().map(str::to_string).ok_or_else(bad))
        .collect()
}

/// Reads the `scenes` object of [`TrainArgs::to_json`] (a run written before `shape_aspect`,
/// `supersample`, `upscaled`, `noise_contrast` and `disparity` existed used their defaults).
fn scene_layout(value: &Value) -> Result<SceneLayout, String> {
    let bad = || "training settings: bad `scenes`".to_string();
    let defaults = SceneLayout::default();
    let pair = |name: &str| {
        let pair = value[name].as_array().filter(|r| r.len() == 2);
        pair.and_then(|r| Some((r[0].as_f64()?, r[1].as_f64()?)))
    };
    let optional_pair = |name: &str, default: (f64, f64)| match value[name] {
        Value::Null => Some(default),
        _ => pair(name),
    };
    Ok(SceneLayout {
        background_depth: value["background_depth"].as_f64().ok_or_else(bad)?,
        shape_radius: pair("shape_radius").ok_or_else(bad)?,
        shape_aspect: optional_pair("shape_aspect", defaults.shape_aspect).ok_or_else(bad)?,
        noise_contrast: optional_pair("noise_contrast", defaults.noise_contrast).ok_or_else(bad)?,
        disparity: optional_pair("disparity", defaults.disparity).ok_or_else(bad)?,
        supersample: match &value["supersample"] {
            Value::Null => 1,
            v => v.as_u64().ok_or_else(bad)? as usize,
        },
        upscaled: match &value["upscaled"] {
            Value::Null => 1,
            v => v.as_u64().ok_or_else(bad)? as usize,
        },
    })
}

/// The command-line and JSON name of a training mode.
pub fn training_name(mode: TrainingMode) -> &'static str {
    match mode {
        TrainingMode::TeacherForced => "teacher-forced",
        TrainingMode::SelfFed => "self-fed",
    }
}

/// The training mode called `name` (`teacher-forced` or `self-fed`).
pub fn parse_training(name: &str) -> Result<TrainingMode, String> {
    match name {
        "teacher-forced" => Ok(TrainingMode::TeacherForced),
        "self-fed" => Ok(TrainingMode::SelfFed),
        other => Err(format!(
            "--training-mode {other}: must be teacher-forced or self-fed"
        )),
    }
}
