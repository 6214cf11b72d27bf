//! Cost volume, aggregation and the initial disparity (spec §7–§8; paper Eq. (1)–(3)): the
//! group-wise correlation volume, the corr stem with feature-guided excitation, the hourglass
//! giving the geometry encoding volume `C_G = R(C_corr)`, the classifier and the soft-argmin.

use crate::autograd::{Tape, Var};
use crate::layers::blocks::{BasicConv3d, FeatureAtt};
use crate::layers::{Conv3d, ConvSpec, Entry, Init, Module};
use crate::tensor::{Float, Tensor};
use std::cell::Cell;

/// `Conv3d(cin → cout, k, stride s, pad k/2)` + BatchNorm3d + LeakyReLU.
fn conv3d<T: Float>(init: &Init, cin: usize, cout: usize, k: usize, s: usize) -> BasicConv3d<T> {
    BasicConv3d::new(init, ConvSpec::new(cin, cout, k).stride(s).padding(k / 2))
}

/// `ConvT3d(cin → cout, 4, stride 2, pad 1)`, doubling `D`, `h`, `w`.
fn deconv3d<T: Float>(init: &Init, cin: usize, cout: usize, norm_act: bool) -> BasicConv3d<T> {
    let spec = ConvSpec::new(cin, cout, 4)
        .stride(2)
        .padding(1)
        .transposed();
    BasicConv3d::with(init, spec, norm_act, norm_act)
}

/// IGEV `hourglass(in_channels = g)` (spec §8.2), widths `g, 2g, 4g, 6g`.
pub struct Hourglass<T: Float> {
    /// `conv1.0` (stride 2) and `conv1.1`: `g → 2g` channels, volume at `D/2 × h/2 × w/2`.
    pub conv1: [BasicConv3d<T>; 2],
    /// `conv2.0` (stride 2) and `conv2.1`: `2g → 4g` channels, volume at 1/4 of `D`, `h`, `w`.
    pub conv2: [BasicConv3d<T>; 2],
    /// `conv3.0` (stride 2) and `conv3.1`: `4g → 6g` channels, volume at 1/8 of `D`, `h`, `w`.
    pub conv3: [BasicConv3d<T>; 2],
    /// `ConvT3d(6g → 4g, 4, stride 2, pad 1)` + BatchNorm + LeakyReLU, back to the `conv2` size.
    pub conv3_up: BasicConv3d<T>,
    /// `ConvT3d(4g → 2g, 4, stride 2, pad 1)` + BatchNorm + LeakyReLU, back to the `conv1` size.
    pub conv2_up: BasicConv3d<T>,
    /// `ConvT3d(2g → g, 4, stride 2, pad 1)` without norm or activation, back to the input size:
    /// its output is `C_G`.
    pub conv1_up: BasicConv3d<T>,
    /// `agg_0.0` (1×1×1, `8g → 4g`), `agg_0.1`, `agg_0.2` (3×3×3) on `cat[conv3_up, conv2]`.
    pub agg_0: [BasicConv3d<T>; 3],
    /// `agg_1.0` (1×1×1, `4g → 2g`), `agg_1.1`, `agg_1.2` (3×3×3) on `cat[conv2_up, conv1]`.
    pub agg_1: [BasicConv3d<T>; 3],
    /// Excitation of the `conv1` volume by the left `x8′` (spec §3.5).
    pub feature_att_8: FeatureAtt<T>,
    /// Excitation of the `conv2` volume by the left `x16′`.
    pub feature_att_16: FeatureAtt<T>,
    /// Excitation of the `conv3` volume by the left `x32`.
    pub feature_att_32: FeatureAtt<T>,
    /// Excitation of the `agg_0` volume by the left `x16′`.
    pub feature_att_up_16: FeatureAtt<T>,
    /// Excitation of the `agg_1` volume by the left `x8′`.
    pub feature_att_up_8: FeatureAtt<T>,
}

impl<T: Float> Hourglass<T> {
    /// For `g` volume channels and feature widths `[_, c8, c16, c32]` of the left feature list.
    pub fn new(init: &Init, g: usize, features: [usize; 4]) -> Self {
        let s = |name: &str| init.sub(name);
        let pair = |name: &str, cin: usize, cout: usize| {
            let scope = s(name);
            [
                conv3d(&scope.sub(0), cin, cout, 3, 2),
                conv3d(&scope.sub(1), cout, cout, 3, 1),
            ]
        };
        let agg = |name: &str, cin: usize, cout: usize| {
            let scope = s(name);
            [
                conv3d(&scope.sub(0), cin, cout, 1, 1),
                conv3d(&scope.sub(1), cout, cout, 3, 1),
                conv3d(&scope.sub(2), cout, cout, 3, 1),
            ]
        };
        let [_, c8, c16, c32] = features;
        Self {
            conv1: pair("conv1", g, 2 * g),
            conv2: pair("conv2", 2 * g, 4 * g),
            conv3: pair("conv3", 4 * g, 6 * g),
            conv3_up: deconv3d(&s("conv3_up"), 6 * g, 4 * g, true),
            conv2_up: deconv3d(&s("conv2_up"), 4 * g, 2 * g, true),
            conv1_up: deconv3d(&s("conv1_up"), 2 * g, g, false),
            agg_0: agg("agg_0", 8 * g, 4 * g),
            agg_1: agg("agg_1", 4 * g, 2 * g),
            feature_att_8: FeatureAtt::new(&s("feature_att_8"), 2 * g, c8),
            feature_att_16: FeatureAtt::new(&s("feature_att_16"), 4 * g, c16),
            feature_att_32: FeatureAtt::new(&s("feature_att_32"), 6 * g, c32),
            feature_att_up_16: FeatureAtt::new(&s("feature_att_up_16"), 4 * g, c16),
            feature_att_up_8: FeatureAtt::new(&s("feature_att_up_8"), 2 * g, c8),
        }
    }

    /// `volume [B, g, D, h, w]` with the left features `[F4, x8′, x16′, x32]` → `C_G`, same shape.
    pub fn forward(&self, tape: &Tape<T>, volume: &Var<T>, features: &[Var<T>; 4]) -> Var<T> {
        let run = |convs: &[BasicConv3d<T>], x: &Var<T>| {
            convs.iter().fold(x.clone(), |x, c| c.forward(tape, &x))
        };
        let conv1 = self
            .feature_att_8
            .forward(tape, &run(&self.conv1, volume), &features[1]);
        let conv2 = self
            .feature_att_16
            .forward(tape, &run(&self.conv2, &conv1), &features[2]);
        let conv3 = self
            .feature_att_32
            .forward(tape, &run(&self.conv3, &conv2), &features[3]);
        let up3 = self.conv3_up.forward(tape, &conv3);
        let agg0 = run(&self.agg_0, &Var::concat(&[&up3, &conv2], 1));
        let agg0 = self.feature_att_up_16.forward(tape, &agg0, &features[2]);
        let up2 = self.conv2_up.forward(tape, &agg0);
        let agg1 = run(&self.agg_1, &Var::concat(&[&up2, &conv1], 1));
        let agg1 = self.feature_att_up_8.forward(tape, &agg1, &features[1]);
        self.conv1_up.forward(tape, &agg1)
    }
}

impl<T: Float> Module<T> for Hourglass<T> {
    fn visit<'a>(&'a self, f: &mut dyn FnMut(Entry<'a, T>)) {
        for c in self.conv1.iter().chain(&self.conv2).chain(&self.conv3) {
            c.visit(f);
        }
        for c in [&self.conv3_up, &self.conv2_up, &self.conv1_up] {
            c.visit(f);
        }
        for c in self.agg_0.iter().chain(&self.agg_1) {
            c.visit(f);
        }
        for a in [
            &self.feature_att_8,
            &self.feature_att_16,
            &self.feature_att_32,
            &self.feature_att_up_16,
            &self.feature_att_up_8,
        ] {
            a.visit(f);
        }
    }
}

/// The volumes of one image pair.
pub struct Volumes<T: Float> {
    /// The group-wise correlation volume, Eq. (1), `[B, g, D, h, w]`.
    pub gwc: Var<T>,
    /// The geometry encoding volume `C_G`, Eq. (2), `[B, g, D, h, w]`.
    pub geometry: Var<T>,
    /// The initial disparity `D0`, Eq. (3), `[B, 1, h, w]` in 1/4-pixel units.
    pub d0: Var<T>,
}

/// `corr_stem`, `corr_feature_att`, `cost_agg` and `classifier` (spec §8), in the model's root
/// scope.
pub struct CostAggregation<T: Float> {
    /// `Conv3d(g → g, 3×3×3)` + BatchNorm + LeakyReLU on the correlation volume (spec §8.1;
    /// `corr_stem`).
    pub corr_stem: BasicConv3d<T>,
    /// Excitation of the `corr_stem` output by the left `F4` (spec §8.1; `corr_feature_att`).
    pub corr_feature_att: FeatureAtt<T>,
    /// The hourglass turning the excited volume into `C_G` (spec §8.2; prefix `cost_agg`).
    pub cost_agg: Hourglass<T>,
    /// `Conv3d(g → 1, 3×3×3, no bias)` on `C_G`: the logits of the soft-argmin (spec §8.3).
    pub classifier: Conv3d<T>,
    /// Correlation groups `G` (8 in every preset).
    pub groups: usize,
    /// Disparity levels `D = max_disp/4` at 1/4 resolution (see [`CostAggregation::levels`]).
    levels: Cell<usize>,
}

impl<T: Float> CostAggregation<T> {
    /// For `groups`, `levels = max_disp/4` and the left feature widths `[F4, x8′, x16′, x32]`.
    pub fn new(init: &Init, groups: usize, levels: usize, features: [usize; 4]) -> Self {
        let g = groups;
        Self {
            corr_stem: conv3d(&init.sub("corr_stem"), g, g, 3, 1),
            corr_feature_att: FeatureAtt::new(&init.sub("corr_feature_att"), g, features[0]),
            cost_agg: Hourglass::new(&init.sub("cost_agg"), g, features),
            classifier: ConvSpec::new(g, 1, 3)
                .padding(1)
                .no_bias()
                .build(&init.sub("classifier")),
            groups,
            levels: Cell::new(levels),
        }
    }

    /// Disparity levels `D` of the volume the next forward builds: `max_disp/4`, unless a caller
    /// of [`CostAggregation::set_levels`] deepened it (no weight depends on `D`).
    pub fn levels(&self) -> usize {
        self.levels.get()
    }

    /// Builds the volume with `levels` disparity levels from the next forward on.
    pub fn set_levels(&self, levels: usize) {
        self.levels.set(levels);
    }

    /// Descriptors `f_l`, `f_r [B, C, h, w]` and the left features `[F4, x8′, x16′, x32]` → volumes
    /// and `D0 = Σ_d d · softmax_d(classifier(C_G))`.
    pub fn forward(
        &self,
        tape: &Tape<T>,
        left: &Var<T>,
        right: &Var<T>,
        features: &[Var<T>; 4],
    ) -> Volumes<T> {
        let gwc = left.gwc_volume(right, self.groups, self.levels());
        let stem = self.corr_stem.forward(tape, &gwc);
        let excited = self.corr_feature_att.forward(tape, &stem, &features[0]);
        let geometry = self.cost_agg.forward(tape, &excited, features);
        let logits = self.classifier.forward(tape, &geometry);
        let [b, _, d, h, w] = logits.shape().try_into().expect("5-D logits");
        let prob = logits.reshape(&[b, d, h, w]).softmax_strided(1);
        let levels = Tensor::from_fn(&[1, d, 1, 1], |i| T::from_usize(i).expect("level"));
        let d0 = prob.mul(&Var::constant(levels)).sum(&[1], true);
        Volumes { gwc, geometry, d0 }
    }
}

impl<T: Float> Module<T> for CostAggregation<T> {
    fn visit<'a>(&'a self, f: &mut dyn FnMut(Entry<'a, T>)) {
        self.corr_stem.visit(f);
        self.corr_feature_att.visit(f);
        self.cost_agg.visit(f);
        self.classifier.visit(f);
    }
}
