//! The whole network (spec §2, paper Fig. 2): every module of `src/dmio/` assembled, with the
//! training forward (§15.1 IGEV loop, §15.3 DMIO teacher-forced bridge) and inference (§15.4,
//! with the padding of §4). Parameter names are IGEV's (§20) plus the DMIO additions (§20.6).

use super::bridge::{bridge_state, inference_time};
use super::config::{Config, TrainingMode, UpdateRule};
use super::context::{Context, ContextNetwork};
use super::cost_volume::{CostAggregation, Volumes};
use super::feature::{Descriptor, FeatureList, FeatureNetwork, Stem};
use super::geometry::GeometryVolume;
use super::refinement::{candidates, guide, Refinement};
use super::update::UpdateBlock;
use super::upsample::context_upsample;
use crate::autograd::{Tape, Var};
use crate::layers::blocks::{Conv2x, Conv2xIn};
use crate::layers::{Conv2d, ConvSpec, Entry, Init, Module};
use crate::tensor::{lit, Float, Tensor};

/// The DMIO (or, with the `igev` preset, IGEV-Stereo) network.
pub struct Dmio<T: Float> {
    /// The configuration the network was built from (saved in every checkpoint's metadata).
    pub config: Config,
    /// The MobileNetV2 feature network with its decoder, shared by both views (spec §5; state_dict
    /// prefix `feature`).
    pub feature: FeatureNetwork<T>,
    /// The stem to 1/2 resolution on the normalised image, giving `stem_2x` (spec §6; prefix
    /// `stem_2`).
    pub stem_2: Stem<T>,
    /// The stem from `stem_2x` to 1/4 resolution, giving `stem_4x` (spec §6; prefix `stem_4`).
    pub stem_4: Stem<T>,
    /// The matching descriptor `desc(conv(F4))` of both views (spec §6; prefixes `conv`, `desc`).
    pub descriptor: Descriptor<T>,
    /// Group-wise correlation, 3-D aggregation and soft-argmin to `D0` (spec §7–§8; prefixes
    /// `corr_stem`, `corr_feature_att`, `cost_agg`, `classifier`).
    pub aggregation: CostAggregation<T>,
    /// First stage of the `D0` upsampling: the left `F4` to `spx4` channels at 1/4 (spec §9; prefix
    /// `spx_4`).
    pub spx_4: Stem<T>,
    /// `Conv2x_IN(spx4 → stem_2)`: the `spx_4` output up to 1/2, merged with the left `stem_2x`
    /// (spec §9; prefix `spx_2`).
    pub spx_2: Conv2xIn<T>,
    /// `ConvT(2·stem_2 → 9, 4×4, stride 2)`: the superpixel-weight logits `[B, 9, H, W]` of the
    /// `D0` upsampling (spec §9; prefix `spx`).
    pub spx: Conv2d<T>,
    /// `Conv2x(mask → stem_2)` with BatchNorm: an iteration's mask feature up to 1/2, merged with
    /// the left `stem_2x` (spec §14.1; prefix `spx_2_gru`).
    pub spx_2_gru: Conv2x<T>,
    /// `ConvT(2·stem_2 → 9, 4×4, stride 2)`: the superpixel-weight logits `[B, 9, H, W]` of each
    /// iteration's upsampling (spec §14.1; prefix `spx_gru`).
    pub spx_gru: Conv2d<T>,
    /// The context network on the left image: initial hidden states and GRU gate biases (spec §10;
    /// prefixes `cnet`, `context_att`, `context_zqr_convs`).
    pub context: ContextNetwork<T>,
    /// The update operator, run once per iteration (spec §12–§13; prefix `update_block`).
    pub update_block: UpdateBlock<T>,
    /// The full-resolution refinement of the answer, when `config.refinement > 0` (not the paper's;
    /// prefix `refinement`).
    pub refinement: Option<Refinement<T>>,
}

/// `ConvT(cin → 9, 4×4, stride 2, pad 1, with bias)`: the superpixel-weight logits at full size.
fn spx_logits<T: Float>(init: &Init, cin: usize) -> Conv2d<T> {
    let spec = ConvSpec::new(cin, 9, 4).stride(2).padding(1).transposed();
    spec.build(&init.sub(0))
}

/// Everything computed before the iterations (spec §2 stages 1–9).
pub struct Encoded<T: Float> {
    /// Left features `[x4′, x8′, x16′, x32]` (x4′ before the stem concat).
    pub features: FeatureList<T>,
    /// The left `stem_2x` `[B, stem[0], H/2, W/2]`, the guide of every upsampling (spec §6, §14.1).
    pub stem_2x: Var<T>,
    /// The left `stem_4x` `[B, stem[1], h, w]`, concatenated into `F4` (spec §6).
    pub stem_4x: Var<T>,
    /// Matching descriptors `f_l`, `f_r`.
    pub descriptors: [Var<T>; 2],
    /// The group-wise correlation volume, `C_G` and `D0` (spec §7–§8).
    pub volumes: Volumes<T>,
    /// The softmax superpixel weights of the `D0` upsampling (training only).
    pub spx: Option<Var<T>>,
    /// The left image's initial hidden states, contexts and gate biases (spec §10).
    pub context: Context<T>,
    /// The combined geometry encoding volume that every iteration looks up (spec §11).
    pub geometry: GeometryVolume<T>,
}

/// The training forward's outputs (spec §15.3).
pub struct TrainOutput<T: Float> {
    /// Everything computed before the iterations; `D0` is `encoded.volumes.d0`.
    pub encoded: Encoded<T>,
    /// `4·D0` upsampled to full resolution, for `L_init`.
    pub d0_full: Var<T>,
    /// The first iteration's lookup `[B, 162, h, w]`.
    pub lookup0: Var<T>,
    /// Every iteration's prediction at 1/4 (`d_{k+1}`) and upsampled to full resolution.
    pub disp: Vec<Var<T>>,
    /// `disp[k]` upsampled, `[B, 1, H, W]` in full-resolution pixels: the inputs of `L_pixel` and
    /// `L_diff`.
    pub disp_full: Vec<Var<T>>,
    /// The last of `disp_full` refined at full resolution, when the network has a refinement.
    pub refined: Option<Var<T>>,
}

/// Spec §4: `2·(I/255) − 1` for images in `[0, 255]`.
pub fn normalise<T: Float>(image: &Tensor<T>) -> Tensor<T> {
    let s: T = lit(2.0 / 255.0);
    image.map(move |v| v * s - T::one())
}

/// Spec §15.3 / A2: `Dgt4[y, x] = gt[4y, 4x]/4`, or `fallback` where that pixel is invalid
/// (`valid < 0.5`, `|gt| ≥ max_disp` or not finite).
pub fn ground_truth_quarter<T: Float>(
    gt: &Tensor<T>,
    valid: &Tensor<T>,
    fallback: &Tensor<T>,
    max_disp: usize,
) -> Tensor<T> {
    let [b, _, hh, ww] = gt.shape().try_into().expect("gt is [B, 1, H, W]");
    let (h, w) = (fallback.shape()[2], fallback.shape()[3]);
    let limit: T = lit(max_disp as f64);
    let quarter: T = lit(0.25);
    Tensor::from_fn(&[b, 1, h, w], |i| {
        let (n, y, x) = (i / (h * w), (i / w) % h, i % w);
        let j = (n * hh + 4 * y) * ww + 4 * x;
        let (g, v) = (gt.data()[j], valid.data()[j]);
        let ok = v >= lit(0.5) && g.is_finite() && g.abs() < limit;
        if ok {
            g * quarter
        } else {
            fallback.data()[i]
        }
    })
}

impl<T: Float> Dmio<T> {
    /// The network of `config` with its initial weights drawn from `seed` (spec §18.5).
    pub fn new(config: Config, seed: u64) -> Self {
        let init = Init::new(seed);
        let w = &config.widths;
        let [s2, s4] = w.stem;
        let feature = FeatureNetwork::new(&init.sub("feature"), &config);
        let [c4, c8, c16, c32] = feature.channels();
        let f4 = c4 + s4;
        let geometry_channels = 2 * 9 * (w.groups + 1);
        Self {
            stem_2: Stem::new(&init.sub("stem_2"), 3, s2, 2),
            stem_4: Stem::new(&init.sub("stem_4"), s2, s4, 2),
            descriptor: Descriptor::new(&init, f4),
            aggregation: CostAggregation::new(
                &init,
                w.groups,
                config.disparity_levels(),
                [f4, c8, c16, c32],
            ),
            spx_4: Stem::new(&init.sub("spx_4"), f4, w.spx4, 1),
            spx_2: Conv2xIn::new(&init.sub("spx_2"), w.spx4, s2, true),
            spx: spx_logits(&init.sub("spx"), 2 * s2),
            spx_2_gru: Conv2x::new(&init.sub("spx_2_gru"), w.mask, s2, true),
            spx_gru: spx_logits(&init.sub("spx_gru"), 2 * s2),
            context: ContextNetwork::new(&init, &config),
            update_block: UpdateBlock::new(&init.sub("update_block"), &config, geometry_channels),
            refinement: (config.refinement > 0)
                .then(|| Refinement::new(&init.sub("refinement"), config.refinement)),
            feature,
            config,
        }
    }

    /// `f` run with the cost volume `depth` full-resolution pixels deep (a positive multiple of
    /// 32) instead of the config's `max_disp`, which is restored afterwards. No weight depends
    /// on the depth; a network trained with one depth may answer differently at another
    /// (`dmio train --volume-depths`).
    pub fn with_volume_depth<R>(&self, depth: usize, f: impl FnOnce() -> R) -> R {
        debug_assert!(
            depth > 0 && depth.is_multiple_of(32),
            "volume depth {depth}"
        );
        self.aggregation.set_levels(depth / 4);
        let result = f();
        self.aggregation.set_levels(self.config.disparity_levels());
        result
    }

    /// Spec §2 stages 1–9 on images in `[0, 255]` (`[B, 3, H, W]`, H and W multiples of 32).
    pub fn encode(
        &self,
        tape: &Tape<T>,
        left: &Tensor<T>,
        right: &Tensor<T>,
        with_spx: bool,
    ) -> Encoded<T> {
        // The images are data: no gradient is wanted for them.
        let (l, r) = (
            Var::constant(normalise(left)),
            Var::constant(normalise(right)),
        );
        let (features, mut fl) = {
            let f = self.feature.forward(tape, &l);
            (f.clone(), f)
        };
        let mut fr = self.feature.forward(tape, &r);
        let stem_2x = self.stem_2.forward(tape, &l);
        let stem_4x = self.stem_4.forward(tape, &stem_2x);
        let stem_4y = self.stem_4.forward(tape, &self.stem_2.forward(tape, &r));
        fl[0] = Var::concat(&[&fl[0], &stem_4x], 1);
        fr[0] = Var::concat(&[&fr[0], &stem_4y], 1);
        let descriptors = [
            self.descriptor.forward(tape, &fl[0]),
            self.descriptor.forward(tape, &fr[0]),
        ];
        let volumes = self
            .aggregation
            .forward(tape, &descriptors[0], &descriptors[1], &fl);
        let spx = with_spx.then(|| {
            let x = self
                .spx_2
                .forward(tape, &self.spx_4.forward(tape, &fl[0]), &stem_2x);
            self.spx.forward(tape, &x).softmax(1)
        });
        let context = self.context.forward(tape, &l);
        let geometry = GeometryVolume::new(&volumes.geometry, &descriptors[0], &descriptors[1]);
        Encoded {
            features,
            stem_2x,
            stem_4x,
            descriptors,
            volumes,
            spx,
            context,
            geometry,
        }
    }

    /// Spec §14.1: `d [B, 1, h, w]` (1/4 units) to full resolution with the learned weights from
    /// the mask feature and the left `stem_2x`.
    pub fn upsample(
        &self,
        tape: &Tape<T>,
        disp: &Var<T>,
        mask: &Var<T>,
        stem_2x: &Var<T>,
    ) -> Var<T> {
        let x = self.spx_2_gru.forward(tape, mask, stem_2x);
        let weights = self.spx_gru.forward(tape, &x).softmax(1);
        context_upsample(&disp.mul_scalar(lit(4.0)), &weights)
    }

    /// The refinement of a full-resolution disparity `disp [B, 1, H, W]` of the images `left`,
    /// `right` (in `[0, 255]`), or `None` for a network without one: `config.refinement_passes`
    /// passes, each on the previous one's answer, with its candidates and guide drawn afresh
    /// from that answer's value (constants, as for the first).
    fn refine_full(
        &self,
        tape: &Tape<T>,
        left: &Tensor<T>,
        right: &Tensor<T>,
        disp: &Var<T>,
    ) -> Option<Var<T>> {
        let refinement = self.refinement.as_ref()?;
        let (left, right) = (normalise(left), normalise(right));
        let mut answer = disp.clone();
        for _ in 0..self.config.refinement_passes {
            let choices = candidates(answer.value(), self.config.refinement_radius);
            let guide = guide(&left, &right, answer.value(), &choices);
            let (guide, choices) = (Var::constant(guide), Var::constant(choices));
            answer = refinement.forward(tape, &answer, &guide, &choices);
        }
        Some(answer)
    }

    /// One update at the disparity input `state` (data), with hidden states carried in `hidden`.
    fn step(
        &self,
        tape: &Tape<T>,
        enc: &Encoded<T>,
        hidden: &mut [Var<T>; 3],
        state: &Tensor<T>,
        times: Option<&[f64]>,
    ) -> (Var<T>, crate::dmio::update::UpdateOutput<T>) {
        let lookup = enc.geometry.lookup(state);
        let t_e = times.and_then(|t| self.update_block.time_embedding(tape, t));
        if self.config.hide_free {
            *hidden = enc.context.hidden.clone();
        }
        let gates = &enc.context.gates;
        let out = self
            .update_block
            .forward(tape, hidden, gates, &lookup, state, t_e.as_ref());
        (lookup, out)
    }

    /// The training forward over `iters` iterations (spec §15.1 for the residual rule, §15.3 for
    /// the bridge): `gt`, `valid` `[B, 1, H, W]`; with the bridge rule `times[k]` are the times of
    /// iteration `k` per sample (see `bridge::training_times`), otherwise `times` is empty.
    #[allow(clippy::too_many_arguments)]
    pub fn train_forward(
        &self,
        tape: &Tape<T>,
        left: &Tensor<T>,
        right: &Tensor<T>,
        gt: &Tensor<T>,
        valid: &Tensor<T>,
        iters: usize,
        times: &[Vec<f64>],
    ) -> TrainOutput<T> {
        let bridge = self.config.update == UpdateRule::Bridge;
        assert!(
            iters > 0 && times.len() == if bridge { iters } else { 0 },
            "train_forward: {iters} iterations need {} time rows, got {}",
            if bridge { iters } else { 0 },
            times.len()
        );
        let enc = self.encode(tape, left, right, true);
        let d0 = enc.volumes.d0.clone();
        let spx = enc.spx.as_ref().expect("training encodes the spx weights");
        let d0_full = context_upsample(&d0.mul_scalar(lit(4.0)), spx);
        let d0_bar = d0.value().clone();
        let gt4 = ground_truth_quarter(gt, valid, &d0_bar, self.config.max_disp);
        let mut hidden = enc.context.hidden.clone();
        let (mut disp, mut disp_full, mut lookup0) = (Vec::new(), Vec::new(), None);
        let mut state = d0_bar.clone();
        for k in 0..iters {
            let t = times.get(k).map(Vec::as_slice);
            if let (Some(t), TrainingMode::TeacherForced) = (t, self.config.training) {
                state = bridge_state(&gt4, &d0_bar, t, self.config.schedule, self.config.bridge);
            }
            let (lookup, out) = self.step(tape, &enc, &mut hidden, &state, t);
            lookup0.get_or_insert(lookup);
            let base = if bridge { &d0_bar } else { &state };
            let d = out.delta.add(&Var::constant(base.clone()));
            state = d.value().clone();
            disp_full.push(self.upsample(tape, &d, &out.mask_feature, &enc.stem_2x));
            disp.push(d);
        }
        let last = disp_full.last().expect("at least one iteration");
        let refined = self.refine_full(tape, left, right, last);
        TrainOutput {
            refined,
            d0_full,
            lookup0: lookup0.expect("at least one iteration"),
            disp,
            disp_full,
            encoded: enc,
        }
    }
}

impl<T: Float> Module<T> for Dmio<T> {
    fn visit<'a>(&'a self, f: &mut dyn FnMut(Entry<'a, T>)) {
        self.feature.visit(f);
        self.stem_2.visit(f);
        self.stem_4.visit(f);
        self.descriptor.visit(f);
        self.aggregation.visit(f);
        self.spx_4.visit(f);
        self.spx_2.visit(f);
        self.spx.visit(f);
        self.spx_2_gru.visit(f);
        self.spx_gru.visit(f);
        self.context.visit(f);
        self.update_block.visit(f);
        self.refinement.visit(f);
    }
}

impl<T: Float> Dmio<T> {
    /// Inference (spec §15.1 test mode, §15.4) on images in `[0, 255]` whose sides are
    /// multiples of 32: no tape, `iters` steps at `t = k/N`, only the last prediction upsampled
    /// (and refined, when the network has a refinement).
    /// Call `set_training(false)` first for the running statistics.
    pub fn infer_aligned(&self, left: &Tensor<T>, right: &Tensor<T>, iters: usize) -> Tensor<T> {
        self.infer_aligned_observed(left, right, iters, &mut |_| {})
    }

    /// [`Dmio::infer_aligned`], showing `observe` each stage as it completes (for progress
    /// reports and for tracing the intermediate tensors).
    pub fn infer_aligned_observed(
        &self,
        left: &Tensor<T>,
        right: &Tensor<T>,
        iters: usize,
        observe: &mut dyn FnMut(Stage<'_, T>),
    ) -> Tensor<T> {
        assert!(iters > 0, "infer: need at least one iteration");
        let tape = Tape::inference();
        let enc = self.encode(&tape, left, right, false);
        observe(Stage::Encoded(&enc));
        let d0 = enc.volumes.d0.value().clone();
        let batch = d0.shape()[0];
        let mut hidden = enc.context.hidden.clone();
        let mut state = d0.clone();
        let mut last = None;
        for k in 0..iters {
            let t = vec![inference_time(k, iters); batch];
            let (lookup, out) = self.step(&tape, &enc, &mut hidden, &state, Some(&t));
            let (next, shown) = match self.config.update {
                UpdateRule::Residual => {
                    let d = out.delta.value().zip_same(&state, "infer", |a, b| a + b);
                    (d.clone(), d)
                }
                UpdateRule::Bridge => {
                    let v = out.delta.value();
                    let d = v.zip_same(&d0, "infer", |a, b| a + b);
                    let next = match self.config.reproject {
                        true => {
                            let keep: T =
                                lit(1.0 - self.config.schedule.beta((k + 1) as f64 / iters as f64));
                            v.zip_same(&d0, "infer", |a, b| b + keep * a)
                        }
                        false => d.clone(),
                    };
                    (next, d)
                }
            };
            observe(Stage::Iteration {
                k,
                lookup: &lookup,
                disp: &shown,
                mask: &out.mask_feature,
                stem_2x: &enc.stem_2x,
            });
            state = next;
            last = Some((shown, out.mask_feature));
        }
        let (disp, mask) = last.expect("at least one iteration");
        let up = self.upsample(&tape, &Var::constant(disp), &mask, &enc.stem_2x);
        match self.refine_full(&tape, left, right, &up) {
            Some(refined) => refined.value().clone(),
            None => up.value().clone(),
        }
    }
}

/// A stage of inference, as [`Dmio::infer_aligned_observed`] shows it.
pub enum Stage<'a, T: Float> {
    /// Features, volumes, `D0` and context are computed (spec §2 stages 1–9).
    Encoded(&'a Encoded<T>),
    /// Update iteration `k` (0-based) is done: its geometry lookup, its 1/4-resolution prediction
    /// `disp` and the mask feature with the left `stem_2x` that would upsample it.
    Iteration {
        /// The iteration's index, 0-based.
        k: usize,
        /// Its geometry lookup `[B, 2·9·(G + 1), h, w]` (162 channels for `G = 8`).
        lookup: &'a Var<T>,
        /// Its prediction `[B, 1, h, w]` in 1/4-pixel units (`D0 + v`, or `δ + Δ` with the residual
        /// rule).
        disp: &'a Tensor<T>,
        /// Its mask feature `[B, mask, h, w]` from `mask_feat_4`.
        mask: &'a Var<T>,
        /// The left `stem_2x` `[B, stem[0], H/2, W/2]`, the upsampler's guide.
        stem_2x: &'a Var<T>,
    },
}
