//! The MobileNetV2 trunk of IGEV's feature network (spec §5.1): timm `mobilenetv2_100` up to its
//! sixth stage, grouped as IGEV groups it (`block0` … `block4`), returning the five outputs at
//! 1/2 … 1/32 resolution.
//!
//! Widths scale with a channel multiplier rounded as timm rounds them (`round_channels`, to a
//! multiple of 8, at least 8), and stage depths with a depth multiplier (timm's `ceil` rule), so
//! that narrow presets keep the same structure; at multipliers 1.0 the shapes are those of §5.1.
//! Initialisation is timm's (spec §18.5): every conv weight normal with
//! `std = √(2 / (k·k·Cout/groups))`, BatchNorm weight 1 and bias 0.

use super::blocks::fan_out_normal;
use super::conv::{Conv2d, ConvSpec};
use super::module::{Entry, Init, Module};
use super::norm::BatchNorm;
use crate::autograd::{Tape, Var};
use crate::tensor::Float;

/// timm `make_divisible(v, divisor)`: `v` rounded to the nearest multiple of `divisor` (at least
/// `divisor`), one multiple up if rounding lost more than 10 %.
pub fn make_divisible(v: f64, divisor: usize) -> usize {
    let d = divisor as f64;
    let rounded = (((v + d / 2.0) as usize) / divisor * divisor).max(divisor);
    match (rounded as f64) < 0.9 * v {
        true => rounded + divisor,
        false => rounded,
    }
}

/// timm `round_channels(channels, multiplier)`: `make_divisible(channels · multiplier, 8)`.
pub fn round_channels(channels: usize, multiplier: f64) -> usize {
    make_divisible(channels as f64 * multiplier, 8)
}

/// The widths and depths of the trunk.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MobileNetConfig {
    /// timm's `channel_multiplier` (1.0 for `mobilenetv2_100`).
    pub multiplier: f64,
    /// timm's `depth_multiplier`: a stage of `r` blocks gets `max(1, ceil(r · depth))`.
    pub depth_multiplier: f64,
}

impl MobileNetConfig {
    /// `mobilenetv2_100`, the trunk of IGEV and DMIO.
    pub fn full() -> Self {
        Self {
            multiplier: 1.0,
            depth_multiplier: 1.0,
        }
    }
}

/// The stages IGEV keeps, from timm's architecture string `ds_r1_k3_s1_c16, ir_r2_k3_s2_e6_c24,
/// ir_r3_k3_s2_e6_c32, ir_r4_k3_s2_e6_c64, ir_r3_k3_s1_e6_c96, ir_r3_k3_s2_e6_c160`:
/// (depthwise-separable?, repeats, stride of the first block, output channels).
const STAGES: [(bool, usize, usize, usize); 6] = [
    (true, 1, 1, 16),
    (false, 2, 2, 24),
    (false, 3, 2, 32),
    (false, 4, 2, 64),
    (false, 3, 1, 96),
    (false, 3, 2, 160),
];

/// IGEV's grouping of the stages: `block0` = stage 0, …, `block3` = stages 3 and 4,
/// `block4` = stage 5 (timm's stage 6, 320 channels, is not used).
const GROUPS: [&[usize]; 5] = [&[0], &[1], &[2], &[3, 4], &[5]];

/// The expansion ratio of every inverted-residual block of MobileNetV2.
const EXPANSION: f64 = 6.0;

/// The stem's width before rounding.
const STEM: usize = 32;

/// A `cin → cout` conv with kernel `k`, stride, padding `k/2`, `groups`, no bias, timm's
/// initialisation.
fn timm_conv<T: Float>(
    init: &Init,
    (cin, cout, k): (usize, usize, usize),
    stride: usize,
    groups: usize,
) -> Conv2d<T> {
    ConvSpec::new(cin, cout, k)
        .stride(stride)
        .padding(k / 2)
        .groups(groups)
        .no_bias()
        .weight_init(fan_out_normal(cout, k * k, groups))
        .build(init)
}

/// timm `DepthwiseSeparableConv` (spec §5.1, "DS"): `bn2(conv_pw(ReLU6(bn1(conv_dw(x)))))`
/// with a 3x3 depthwise `conv_dw` of stride s, plus `x` iff `s = 1` and `in = out`.
pub struct DepthwiseSeparable<T: Float> {
    /// The 3x3 depthwise conv of stride s, `in → in` (state_dict prefix `conv_dw`).
    pub conv_dw: Conv2d<T>,
    /// The BatchNorm after `conv_dw`, over `in` channels (state_dict prefix `bn1`).
    pub bn1: BatchNorm<T>,
    /// The 1x1 pointwise conv `in → out` (state_dict prefix `conv_pw`).
    pub conv_pw: Conv2d<T>,
    /// The BatchNorm after `conv_pw`, over `out` channels (state_dict prefix `bn2`).
    pub bn2: BatchNorm<T>,
    /// Whether `x` is added to the output: true iff `s = 1` and `in = out`.
    pub has_skip: bool,
}

impl<T: Float> DepthwiseSeparable<T> {
    /// A DS block `cin → cout` with stride `stride`.
    pub fn new(init: &Init, cin: usize, cout: usize, stride: usize) -> Self {
        Self {
            conv_dw: timm_conv(&init.sub("conv_dw"), (cin, cin, 3), stride, cin),
            bn1: BatchNorm::new(&init.sub("bn1"), cin, 2),
            conv_pw: timm_conv(&init.sub("conv_pw"), (cin, cout, 1), 1, 1),
            bn2: BatchNorm::new(&init.sub("bn2"), cout, 2),
            has_skip: stride == 1 && cin == cout,
        }
    }

    /// `x [B, in, H, W]` → `[B, out, H/s, W/s]`.
    pub fn forward(&self, tape: &Tape<T>, x: &Var<T>) -> Var<T> {
        let y = self
            .bn1
            .forward(tape, &self.conv_dw.forward(tape, x))
            .relu6();
        let y = self.bn2.forward(tape, &self.conv_pw.forward(tape, &y));
        match self.has_skip {
            true => y.add(x),
            false => y,
        }
    }
}

impl<T: Float> Module<T> for DepthwiseSeparable<T> {
    fn visit<'a>(&'a self, f: &mut dyn FnMut(Entry<'a, T>)) {
        self.conv_dw.visit(f);
        self.bn1.visit(f);
        self.conv_pw.visit(f);
        self.bn2.visit(f);
    }
}

/// timm `InvertedResidual` (spec §5.1, "IR", expansion 6): `conv_pw` 1x1 `in → mid` → bn1 →
/// ReLU6 → 3x3 depthwise `conv_dw` of stride s → bn2 → ReLU6 → `conv_pwl` 1x1 `mid → out` → bn3
/// (linear), plus `x` iff `s = 1` and `in = out`; `mid = make_divisible(6·in, 8)`.
pub struct InvertedResidual<T: Float> {
    /// The 1x1 expansion conv `in → mid` (state_dict prefix `conv_pw`).
    pub conv_pw: Conv2d<T>,
    /// The BatchNorm after `conv_pw`, over `mid` channels (state_dict prefix `bn1`).
    pub bn1: BatchNorm<T>,
    /// The 3x3 depthwise conv of stride s, `mid → mid` (state_dict prefix `conv_dw`).
    pub conv_dw: Conv2d<T>,
    /// The BatchNorm after `conv_dw`, over `mid` channels (state_dict prefix `bn2`).
    pub bn2: BatchNorm<T>,
    /// The 1x1 linear projection conv `mid → out` (state_dict prefix `conv_pwl`).
    pub conv_pwl: Conv2d<T>,
    /// The BatchNorm after `conv_pwl`, over `out` channels, no activation after it (prefix `bn3`).
    pub bn3: BatchNorm<T>,
    /// Whether `x` is added to the output: true iff `s = 1` and `in = out`.
    pub has_skip: bool,
}

impl<T: Float> InvertedResidual<T> {
    /// An IR block `cin → cout` with stride `stride` and expansion 6.
    pub fn new(init: &Init, cin: usize, cout: usize, stride: usize) -> Self {
        let mid = make_divisible(cin as f64 * EXPANSION, 8);
        Self {
            conv_pw: timm_conv(&init.sub("conv_pw"), (cin, mid, 1), 1, 1),
            bn1: BatchNorm::new(&init.sub("bn1"), mid, 2),
            conv_dw: timm_conv(&init.sub("conv_dw"), (mid, mid, 3), stride, mid),
            bn2: BatchNorm::new(&init.sub("bn2"), mid, 2),
            conv_pwl: timm_conv(&init.sub("conv_pwl"), (mid, cout, 1), 1, 1),
            bn3: BatchNorm::new(&init.sub("bn3"), cout, 2),
            has_skip: stride == 1 && cin == cout,
        }
    }

    /// `x [B, in, H, W]` → `[B, out, H/s, W/s]`.
    pub fn forward(&self, tape: &Tape<T>, x: &Var<T>) -> Var<T> {
        let y = self
            .bn1
            .forward(tape, &self.conv_pw.forward(tape, x))
            .relu6();
        let y = self
            .bn2
            .forward(tape, &self.conv_dw.forward(tape, &y))
            .relu6();
        let y = self.bn3.forward(tape, &self.conv_pwl.forward(tape, &y));
        match self.has_skip {
            true => y.add(x),
            false => y,
        }
    }
}

impl<T: Float> Module<T> for InvertedResidual<T> {
    fn visit<'a>(&'a self, f: &mut dyn FnMut(Entry<'a, T>)) {
        self.conv_pw.visit(f);
        self.bn1.visit(f);
        self.conv_dw.visit(f);
        self.bn2.visit(f);
        self.conv_pwl.visit(f);
        self.bn3.visit(f);
    }
}

/// One block of the trunk.
pub enum TrunkBlock<T: Float> {
    /// A depthwise-separable block (stage 0).
    Ds(DepthwiseSeparable<T>),
    /// An inverted-residual block (stages 1 to 5).
    Ir(InvertedResidual<T>),
}

impl<T: Float> TrunkBlock<T> {
    fn forward(&self, tape: &Tape<T>, x: &Var<T>) -> Var<T> {
        match self {
            TrunkBlock::Ds(b) => b.forward(tape, x),
            TrunkBlock::Ir(b) => b.forward(tape, x),
        }
    }
}

impl<T: Float> Module<T> for TrunkBlock<T> {
    fn visit<'a>(&'a self, f: &mut dyn FnMut(Entry<'a, T>)) {
        match self {
            TrunkBlock::Ds(b) => b.visit(f),
            TrunkBlock::Ir(b) => b.visit(f),
        }
    }
}

/// The trunk: `conv_stem` (3x3 stride 2, `3 → 32`) → `bn1` → ReLU6, then `block0` … `block4`,
/// each a list of timm stages, each a list of blocks: `blocks[g][i][j]` is named
/// `block{g}.{i}.{j}` (e.g. `block1.0.1.conv_pwl.weight`, spec §5.1 / §20.2).
pub struct MobileNetV2<T: Float> {
    /// The stem conv, 3x3 stride 2, `3 → 32` at full width (state_dict prefix `conv_stem`).
    pub conv_stem: Conv2d<T>,
    /// The BatchNorm after the stem, followed by ReLU6 (state_dict prefix `bn1`).
    pub bn1: BatchNorm<T>,
    /// The blocks: `blocks[g][i][j]`, named `block{g}.{i}.{j}`, is block `j` of the `i`-th timm
    /// stage of group `g`.
    pub blocks: Vec<Vec<Vec<TrunkBlock<T>>>>,
    /// The output channels of `block0` … `block4` (16, 24, 32, 96, 160 at full width).
    pub channels: [usize; 5],
}

impl<T: Float> MobileNetV2<T> {
    /// The trunk in `init`'s scope (IGEV builds it directly in `feature`).
    pub fn new(init: &Init, config: MobileNetConfig) -> Self {
        let mut cin = round_channels(STEM, config.multiplier);
        let conv_stem = timm_conv(&init.sub("conv_stem"), (3, cin, 3), 2, 1);
        let bn1 = BatchNorm::new(&init.sub("bn1"), cin, 2);
        let mut channels = [0; 5];
        let mut blocks = Vec::new();
        for (g, stages) in GROUPS.iter().enumerate() {
            let group_init = init.sub(format!("block{g}"));
            let mut group = Vec::new();
            for (i, &stage) in stages.iter().enumerate() {
                let (ds, repeats, stride, c) = STAGES[stage];
                let cout = round_channels(c, config.multiplier);
                let depth = ((repeats as f64 * config.depth_multiplier).ceil() as usize).max(1);
                let stage_init = group_init.sub(i);
                let stage_blocks = (0..depth)
                    .map(|j| {
                        let block_init = stage_init.sub(j);
                        let (s, block_in) = if j == 0 { (stride, cin) } else { (1, cout) };
                        match ds {
                            true => TrunkBlock::Ds(DepthwiseSeparable::new(
                                &block_init,
                                block_in,
                                cout,
                                s,
                            )),
                            false => TrunkBlock::Ir(InvertedResidual::new(
                                &block_init,
                                block_in,
                                cout,
                                s,
                            )),
                        }
                    })
                    .collect();
                group.push(stage_blocks);
                cin = cout;
            }
            channels[g] = cin;
            blocks.push(group);
        }
        Self {
            conv_stem,
            bn1,
            blocks,
            channels,
        }
    }

    /// `x [B, 3, H, W]` (H, W divisible by 32) → `[x2, x4, x8, x16, x32]`, the outputs of
    /// `block0` … `block4` at 1/2, 1/4, 1/8, 1/16 and 1/32 resolution.
    pub fn forward(&self, tape: &Tape<T>, x: &Var<T>) -> Vec<Var<T>> {
        let mut x = self
            .bn1
            .forward(tape, &self.conv_stem.forward(tape, x))
            .relu6();
        let mut outputs = Vec::with_capacity(self.blocks.len());
        for group in &self.blocks {
            for block in group.iter().flatten() {
                x = block.forward(tape, &x);
            }
            outputs.push(x.clone());
        }
        outputs
    }
}

impl<T: Float> Module<T> for MobileNetV2<T> {
    fn visit<'a>(&'a self, f: &mut dyn FnMut(Entry<'a, T>)) {
        self.conv_stem.visit(f);
        self.bn1.visit(f);
        for group in &self.blocks {
            for block in group.iter().flatten() {
                block.visit(f);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// timm's rounding on values worked out by hand: exact multiples stay, small widths go to
    /// the minimum 8, a round-down that loses more than 10 % goes one multiple up.
    #[test]
    fn rounding_follows_timm() {
        assert_eq!(round_channels(32, 1.0), 32);
        assert_eq!(round_channels(160, 1.0), 160);
        assert_eq!(round_channels(16, 0.25), 8);
        assert_eq!(round_channels(160, 0.1), 16);
        assert_eq!(round_channels(64, 0.1), 8);
        assert_eq!(round_channels(96, 0.1), 16); // 9.6 → 8 < 8.64 → 16
        assert_eq!(round_channels(24, 0.75), 24); // 18 → 16 < 16.2 → 24
        assert_eq!(make_divisible(18.0, 8), 24);
        assert_eq!(make_divisible(44.0, 8), 48);
        assert_eq!(make_divisible(12.0, 8), 16);
    }
}
