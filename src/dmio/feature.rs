//! The feature network, the stems and the matching descriptors (spec §5–§6; IGEV `Feature`,
//! `stem_2`, `stem_4`, `conv`, `desc`): shared weights for the left and right views.

use super::config::Config;
use crate::autograd::{Tape, Var};
use crate::layers::blocks::{BasicConvIn, Conv2xIn};
use crate::layers::mobilenet::{MobileNetConfig, MobileNetV2};
use crate::layers::{Conv2d, ConvSpec, Entry, Init, Module};
use crate::tensor::Float;

/// The decoded feature list `[x4′, x8′, x16′, x32]` (spec §5.2), with `x4′` later replaced by
/// `F4 = cat[x4′, stem_4x]` (§6).
pub type FeatureList<T> = [Var<T>; 4];

/// IGEV `Feature`: the MobileNetV2 trunk and the InstanceNorm decoder to 1/4 (spec §5).
pub struct FeatureNetwork<T: Float> {
    /// The MobileNetV2 trunk giving `[x2, x4, x8, x16, x32]` (spec §5.1; `feature.conv_stem`,
    /// `feature.bn1`, `feature.block0` … `feature.block4`).
    pub trunk: MobileNetV2<T>,
    /// `Conv2x_IN(c32 → c16)`: `x32` up to 1/16, merged with the trunk's `x16` into `x16′`
    /// (`2·c16` channels).
    pub deconv32_16: Conv2xIn<T>,
    /// `Conv2x_IN(2·c16 → c8)`: `x16′` up to 1/8, merged with the trunk's `x8` into `x8′`
    /// (`2·c8` channels).
    pub deconv16_8: Conv2xIn<T>,
    /// `Conv2x_IN(2·c8 → c4)`: `x8′` up to 1/4, merged with the trunk's `x4` (`2·c4` channels).
    pub deconv8_4: Conv2xIn<T>,
    /// `BasicConv_IN(2·c4 → 2·c4, 3×3)` after `deconv8_4`, giving `x4′`.
    pub conv4: BasicConvIn<T>,
}

impl<T: Float> FeatureNetwork<T> {
    /// In scope `feature`, at the trunk width of `config`.
    pub fn new(init: &Init, config: &Config) -> Self {
        let trunk = MobileNetV2::new(
            init,
            MobileNetConfig {
                multiplier: config.widths.mobilenet_multiplier,
                depth_multiplier: 1.0,
            },
        );
        let [_, c4, c8, c16, c32] = trunk.channels;
        let conv3 = |cin, cout| ConvSpec::new(cin, cout, 3).padding(1);
        Self {
            deconv32_16: Conv2xIn::new(&init.sub("deconv32_16"), c32, c16, true),
            deconv16_8: Conv2xIn::new(&init.sub("deconv16_8"), 2 * c16, c8, true),
            deconv8_4: Conv2xIn::new(&init.sub("deconv8_4"), 2 * c8, c4, true),
            conv4: BasicConvIn::new(&init.sub("conv4"), conv3(2 * c4, 2 * c4)),
            trunk,
        }
    }

    /// The channels of `[x4′, x8′, x16′, x32]`: `[2c4, 2c8, 2c16, c32]` (48, 64, 192, 160).
    pub fn channels(&self) -> [usize; 4] {
        let [_, c4, c8, c16, c32] = self.trunk.channels;
        [2 * c4, 2 * c8, 2 * c16, c32]
    }

    /// `image [B, 3, H, W]` (normalised) → `[x4′, x8′, x16′, x32]`.
    pub fn forward(&self, tape: &Tape<T>, image: &Var<T>) -> FeatureList<T> {
        let t = self.trunk.forward(tape, image);
        let (x4, x8, x16, x32) = (&t[1], &t[2], &t[3], &t[4]);
        let y16 = self.deconv32_16.forward(tape, x32, x16);
        let y8 = self.deconv16_8.forward(tape, &y16, x8);
        let y4 = self
            .conv4
            .forward(tape, &self.deconv8_4.forward(tape, &y8, x4));
        [y4, y8, y16, x32.clone()]
    }
}

impl<T: Float> Module<T> for FeatureNetwork<T> {
    fn visit<'a>(&'a self, f: &mut dyn FnMut(Entry<'a, T>)) {
        self.trunk.visit(f);
        self.deconv32_16.visit(f);
        self.deconv16_8.visit(f);
        self.deconv8_4.visit(f);
        self.conv4.visit(f);
    }
}

/// A stem stage (`stem_2`, `stem_4`, and `spx_4` has the same form, spec §6, §9):
/// `BasicConv_IN(in → out, 3×3, stride s)` → `Conv(out → out, 3×3, no bias)` → InstanceNorm → ReLU.
pub struct Stem<T: Float> {
    /// `BasicConv_IN(in → out, 3×3, stride s, pad 1)` (`<scope>.0`).
    pub first: BasicConvIn<T>,
    /// `Conv(out → out, 3×3, pad 1, no bias)` (`<scope>.1`), followed by InstanceNorm and ReLU.
    pub second: Conv2d<T>,
}

impl<T: Float> Stem<T> {
    /// Names `<scope>.0.conv.weight`, `<scope>.1.weight`.
    pub fn new(init: &Init, cin: usize, cout: usize, stride: usize) -> Self {
        let first = ConvSpec::new(cin, cout, 3).stride(stride).padding(1);
        Self {
            first: BasicConvIn::new(&init.sub(0), first),
            second: ConvSpec::new(cout, cout, 3)
                .padding(1)
                .no_bias()
                .build(&init.sub(1)),
        }
    }

    /// `x [B, in, H, W]` → `[B, out, H/s, W/s]`.
    pub fn forward(&self, tape: &Tape<T>, x: &Var<T>) -> Var<T> {
        let y = self.second.forward(tape, &self.first.forward(tape, x));
        y.instance_norm2d(None, None).relu()
    }
}

impl<T: Float> Module<T> for Stem<T> {
    fn visit<'a>(&'a self, f: &mut dyn FnMut(Entry<'a, T>)) {
        self.first.visit(f);
        self.second.visit(f);
    }
}

/// The matching descriptor (spec §6): `desc(conv(F4))`, `conv` = BasicConv_IN 3×3, `desc` = 1×1
/// with bias; names `conv.conv.weight`, `desc.weight`, `desc.bias` in the model's root scope.
pub struct Descriptor<T: Float> {
    /// `BasicConv_IN(C → C, 3×3, pad 1)` (state_dict prefix `conv`).
    pub conv: BasicConvIn<T>,
    /// `Conv(C → C, 1×1, with bias)` (prefix `desc`).
    pub desc: Conv2d<T>,
}

impl<T: Float> Descriptor<T> {
    /// Over `channels` = the width of `F4`.
    pub fn new(init: &Init, channels: usize) -> Self {
        let spec = ConvSpec::new(channels, channels, 3).padding(1);
        Self {
            conv: BasicConvIn::new(&init.sub("conv"), spec),
            desc: ConvSpec::new(channels, channels, 1).build(&init.sub("desc")),
        }
    }

    /// `F4 [B, C, h, w]` → descriptors `[B, C, h, w]`.
    pub fn forward(&self, tape: &Tape<T>, f4: &Var<T>) -> Var<T> {
        self.desc.forward(tape, &self.conv.forward(tape, f4))
    }
}

impl<T: Float> Module<T> for Descriptor<T> {
    fn visit<'a>(&'a self, f: &mut dyn FnMut(Entry<'a, T>)) {
        self.conv.visit(f);
        self.desc.visit(f);
    }
}
