//! The network configuration: every switch of the paper's ablation (Table 1), the bridge and its
//! schedule, iteration counts and channel widths, with the presets `igev`, `dmio` and `tiny`
//! (spec §22 default table; the `tiny` widths are ours). A config travels with every checkpoint
//! as JSON and is validated on load, naming the bad field.

use super::bridge::{BridgeForm, Schedule};
use super::refinement::{DEFAULT_CANDIDATE_RADIUS, DEFAULT_PASSES};
use std::fmt;

/// How the update operator's output becomes the next disparity.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum UpdateRule {
    /// IGEV: `δ_{k+1} = δ_k + Δ_k` (spec §15.1).
    Residual,
    /// DMIO: `d_{k+1} = D0 + v_k` (spec §15.3–15.4, Eq. (11)).
    Bridge,
}

/// What the disparity input of each training iteration is (spec A4).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TrainingMode {
    /// The bridge state built from the ground truth (spec §15.3, ours).
    TeacherForced,
    /// The detached previous prediction (IGEV-style).
    SelfFed,
}

/// Channel widths (spec §5–§14 at the full size).
#[derive(Clone, Debug, PartialEq)]
pub struct Widths {
    /// MobileNetV2 channel multiplier (timm rounding to multiples of 8).
    pub mobilenet_multiplier: f64,
    /// `stem_2`, `stem_4` output channels.
    pub stem: [usize; 2],
    /// Group-wise correlation groups; the hourglass widths are `2g, 4g, 6g`.
    pub groups: usize,
    /// Context encoder widths: conv1/layer1, layer2, layer3..5; the last is also the hidden and
    /// context dimension of the GRUs.
    pub context: [usize; 3],
    /// Motion-encoder branch widths.
    pub motion: usize,
    /// Hidden width of the disparity head.
    pub head: usize,
    /// Mask-feature channels of the upsampler.
    pub mask: usize,
    /// Output channels of `spx_4`.
    pub spx4: usize,
    /// Heads of the channel and agent attentions.
    pub heads: usize,
    /// Agent-attention pooling grid `P` (`P²` agents).
    pub agent_grid: usize,
    /// Hidden width of the time encoder's MLP.
    pub time_hidden: usize,
}

/// Everything that fixes a network's graph and its iteration loop.
#[derive(Clone, Debug, PartialEq)]
pub struct Config {
    /// The preset this config started from (informative).
    pub preset: String,
    /// DMIO's channel self-attention on the context branch (paper Eq. (5), spec §10.2; state_dict
    /// prefix `context_att`); on in `dmio` and `tiny`.
    pub channel_attention: bool,
    /// The optional GDFN feed-forward inside the channel attention (Table 1 "FFN", spec §10.2);
    /// needs `channel_attention`; off in every preset.
    pub ffn: bool,
    /// SMISH (paper Eq. (6)) on the context branch, after the channel attention when that is on
    /// (spec §10.2); on in `dmio` and `tiny`.
    pub smish: bool,
    /// The time encoder (spec §13) and the time conditioning of the motion encoder and the T-GRU
    /// (§12.2, §12.6); on exactly when `update` is `UpdateRule::Bridge`.
    pub time_encoder: bool,
    /// Agent attention on the motion feature (paper Eq. (15), spec §12.3;
    /// `update_block.agent_att`); on in `dmio` and `tiny`.
    pub agent_attention: bool,
    /// The "Hide-free" ablation (Table 1, spec §15.5): the hidden states are reset to their initial
    /// tanh values before every iteration; off in every preset.
    pub hide_free: bool,
    /// How the update operator's output becomes the next disparity: `Residual` in `igev` and
    /// `tiny-igev`, `Bridge` in `dmio` and `tiny`.
    pub update: UpdateRule,
    /// How a bridge state mixes the ground truth and `D0` (spec §16.3, A3); linear in every preset.
    pub bridge: BridgeForm,
    /// The schedule `β(t)` of the bridge states and of the inference re-projection (spec §16);
    /// sigmoid (−3, 3, τ = 1.1) in every preset.
    pub schedule: Schedule,
    /// The disparity input of each training iteration under the bridge rule (spec A4): self-fed in
    /// `igev`, teacher-forced in DMIO; the residual rule always feeds its previous prediction.
    pub training: TrainingMode,
    /// Spec §15.4's optional re-projection onto the bridge at inference.
    pub reproject: bool,
    /// Update iterations `N` of a training forward: 22 (`igev`, `dmio`), 8 (`tiny`); a training run
    /// stores its `--iters` here.
    pub train_iters: usize,
    /// Default update iterations at inference: 32 (`igev`, `dmio`), 8 (`tiny`).
    pub infer_iters: usize,
    /// Maximum disparity at full resolution; `max_disp/4` levels at 1/4.
    pub max_disp: usize,
    /// The channel widths of every module.
    pub widths: Widths,
    /// Width of the full-resolution refinement after the last upsampling (`refinement::Refinement`;
    /// not the paper's, ours); 0, off, in every preset.
    pub refinement: usize,
    /// Half-width in full-resolution pixels of the window whose lowest and highest disparities
    /// the refinement slides between (`refinement::candidates`); 4
    /// (`refinement::DEFAULT_CANDIDATE_RADIUS`) in every preset.
    pub refinement_radius: usize,
    /// How many times the refinement runs, each pass on the previous one's answer with its
    /// candidates drawn afresh around it (`refinement::Refinement::forward`); 1
    /// (`refinement::DEFAULT_PASSES`) in every preset.
    pub refinement_passes: usize,
}

/// A config that cannot be used: the field at fault and why.
#[derive(Clone, Debug, PartialEq)]
pub struct ConfigError {
    /// The dotted name of the field at fault as in the JSON form (e.g. `widths.heads`,
    /// `schedule.kind`).
    pub field: String,
    /// What is wrong with its value.
    pub problem: String,
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "config field {:?}: {}", self.field, self.problem)
    }
}

impl std::error::Error for ConfigError {}

fn bad(field: &str, problem: impl Into<String>) -> ConfigError {
    ConfigError {
        field: field.to_string(),
        problem: problem.into(),
    }
}

impl Config {
    /// IGEV-Stereo with every DMIO addition off: the paper's baseline (Table 1).
    pub fn igev() -> Self {
        Self {
            preset: "igev".into(),
            channel_attention: false,
            ffn: false,
            smish: false,
            time_encoder: false,
            agent_attention: false,
            hide_free: false,
            update: UpdateRule::Residual,
            bridge: BridgeForm::Linear,
            schedule: Schedule::default(),
            training: TrainingMode::SelfFed,
            reproject: false,
            train_iters: 22,
            infer_iters: 32,
            max_disp: 192,
            widths: Widths {
                mobilenet_multiplier: 1.0,
                stem: [32, 48],
                groups: 8,
                context: [64, 96, 128],
                motion: 64,
                head: 256,
                mask: 32,
                spx4: 24,
                heads: 4,
                agent_grid: 7,
                time_hidden: 512,
            },
            refinement: 0,
            refinement_radius: DEFAULT_CANDIDATE_RADIUS,
            refinement_passes: DEFAULT_PASSES,
        }
    }

    /// The full DMIO model (spec §22 default table).
    pub fn dmio() -> Self {
        Self {
            preset: "dmio".into(),
            channel_attention: true,
            smish: true,
            time_encoder: true,
            agent_attention: true,
            update: UpdateRule::Bridge,
            training: TrainingMode::TeacherForced,
            ..Self::igev()
        }
    }

    /// The DMIO graph with narrow channels and max disparity 96, small enough to train on two
    /// cores (ours).
    pub fn tiny() -> Self {
        Self {
            preset: "tiny".into(),
            train_iters: 8,
            infer_iters: 8,
            max_disp: 96,
            widths: Widths {
                mobilenet_multiplier: 0.5,
                stem: [16, 16],
                groups: 8,
                context: [32, 48, 64],
                motion: 32,
                head: 64,
                mask: 16,
                spx4: 16,
                heads: 4,
                agent_grid: 7,
                time_hidden: 256,
            },
            ..Self::dmio()
        }
    }

    /// The `igev` baseline at the widths of [`Config::tiny`]: every DMIO addition off, the
    /// residual update, self-fed training (ours; the baseline of the small-scale ablation).
    pub fn tiny_igev() -> Self {
        let igev = Self::igev();
        Self {
            preset: "tiny-igev".into(),
            channel_attention: igev.channel_attention,
            smish: igev.smish,
            time_encoder: igev.time_encoder,
            agent_attention: igev.agent_attention,
            update: igev.update,
            training: igev.training,
            ..Self::tiny()
        }
    }

    /// The preset called `name`.
    pub fn preset(name: &str) -> Result<Self, ConfigError> {
        match name {
            "igev" => Ok(Self::igev()),
            "dmio" => Ok(Self::dmio()),
            "tiny" => Ok(Self::tiny()),
            "tiny-igev" => Ok(Self::tiny_igev()),
            other => Err(bad(
                "preset",
                format!("unknown preset {other:?} (igev, dmio, tiny, tiny-igev)"),
            )),
        }
    }

    /// The hidden (= context) dimension of the GRUs.
    pub fn hidden(&self) -> usize {
        self.widths.context[2]
    }

    /// Disparity levels at 1/4 resolution.
    pub fn disparity_levels(&self) -> usize {
        self.max_disp / 4
    }

    /// Checks that the numbers fit together; the error names the first bad field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let w = &self.widths;
        let positive = [
            ("widths.stem", w.stem[0].min(w.stem[1])),
            ("widths.groups", w.groups),
            (
                "widths.context",
                w.context.iter().copied().min().unwrap_or(0),
            ),
            ("widths.motion", w.motion),
            ("widths.head", w.head),
            ("widths.mask", w.mask),
            ("widths.spx4", w.spx4),
            ("widths.heads", w.heads),
            ("widths.agent_grid", w.agent_grid),
            ("widths.time_hidden", w.time_hidden),
            ("train_iters", self.train_iters),
            ("infer_iters", self.infer_iters),
            ("refinement_radius", self.refinement_radius),
            ("refinement_passes", self.refinement_passes),
        ];
        if let Some((field, _)) = positive.iter().find(|(_, v)| *v == 0) {
            return Err(bad(field, "must be at least 1"));
        }
        if !(w.mobilenet_multiplier > 0.0 && w.mobilenet_multiplier <= 4.0) {
            return Err(bad("widths.mobilenet_multiplier", "must be in (0, 4]"));
        }
        if self.max_disp == 0 || !self.max_disp.is_multiple_of(32) {
            return Err(bad(
                "max_disp",
                format!(
                    "{} is not a positive multiple of 32 (the hourglass halves max_disp/4 three times)",
                    self.max_disp
                ),
            ));
        }
        if !self.hidden().is_multiple_of(w.heads) {
            return Err(bad(
                "widths.heads",
                format!(
                    "{} heads do not divide the hidden width {}",
                    w.heads,
                    self.hidden()
                ),
            ));
        }
        if self.hidden() < 2 {
            return Err(bad("widths.context", "the hidden width must be at least 2"));
        }
        if self.ffn && !self.channel_attention {
            return Err(bad("ffn", "the FFN sits inside the channel attention"));
        }
        if self.time_encoder != (self.update == UpdateRule::Bridge) {
            return Err(bad(
                "update",
                "the bridge update rule and the time encoder go together",
            ));
        }
        if let Schedule::Sigmoid { start, end, tau } = self.schedule {
            if !(tau > 0.0 && end > start) {
                return Err(bad("schedule", "sigmoid needs tau > 0 and end > start"));
            }
        }
        Ok(())
    }
}
