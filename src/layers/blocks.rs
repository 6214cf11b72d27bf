//! The convolution blocks of IGEV (`core/submodule.py`) and RAFT-Stereo (`core/extractor.py`),
//! spec §3: `BasicConv` (BatchNorm flavour, 2-D/3-D, normal/transposed), `BasicConv_IN`,
//! `Conv2x` / `Conv2x_IN` (upsample and merge with a skip), RAFT-Stereo's `ResidualBlock` and
//! `BottleneckBlock`, and `FeatureAtt` (feature-guided excitation of a cost volume).
//!
//! Every block takes its widths as arguments; parameter names are the PyTorch state_dict names
//! relative to the [`Init`] scope the block is built in.

use super::conv::{Conv, Conv2d, ConvSpec, WeightInit};
use super::module::{Entry, Init, Module};
use super::norm::BatchNorm;
use crate::autograd::{Tape, Var};
use crate::tensor::{lit, Float};

/// PyTorch's default LeakyReLU slope, the activation of every `BasicConv` (spec §1.2).
pub const LEAKY_SLOPE: f64 = 0.01;

/// The normal initialisation with fan-out scaling, `std = √(2 / (k^N · Cout / groups))`:
/// timm's MobileNet convs and, with `groups = 1`, PyTorch's `kaiming_normal_(mode="fan_out",
/// nonlinearity="relu")` of IGEV's context encoder (spec §18.5). `taps` is `k^N`.
pub fn fan_out_normal(cout: usize, taps: usize, groups: usize) -> WeightInit {
    WeightInit::Normal {
        std: (2.0 * groups as f64 / (taps * cout) as f64).sqrt(),
    }
}

/// The number of output channels of a built convolution (its weight is `[Cout, …]`, or
/// `[Cin, Cout/groups, …]` when transposed).
fn out_channels<T: Float, const N: usize>(conv: &Conv<T, N>) -> usize {
    let shape = conv.weight.value().shape().to_vec();
    match conv.transposed {
        false => shape[0],
        true => shape[1] * conv.args.groups,
    }
}

/// IGEV `BasicConv` (spec §3.1): `conv (no bias) → [BatchNorm if bn] → [LeakyReLU(0.01) if relu]`
/// over `N` = 2 or 3 spatial axes. The BatchNorm (`bn.*`) exists even when `use_bn` is false, as
/// in IGEV, so that the state_dict names match; it is then never applied.
pub struct BasicConv<T: Float, const N: usize> {
    /// The convolution, without bias (state_dict prefix `conv`).
    pub conv: Conv<T, N>,
    /// The BatchNorm over the output channels (state_dict prefix `bn`); applied only if `use_bn`.
    pub bn: BatchNorm<T>,
    /// Whether the BatchNorm is applied (IGEV's `bn`).
    pub use_bn: bool,
    /// Whether the LeakyReLU(0.01) is applied (IGEV's `relu`).
    pub relu: bool,
}

/// `BasicConv(..., is_3d=False)`.
pub type BasicConv2d<T> = BasicConv<T, 2>;
/// `BasicConv(..., is_3d=True)`.
pub type BasicConv3d<T> = BasicConv<T, 3>;

impl<T: Float, const N: usize> BasicConv<T, N> {
    /// With BatchNorm and LeakyReLU; `spec` gives channels, kernel, stride, padding and whether
    /// the conv is transposed (its bias is dropped: `conv.weight` is the only conv parameter).
    pub fn new(init: &Init, spec: ConvSpec<N>) -> Self {
        Self::with(init, spec, true, true)
    }

    /// With the BatchNorm and the LeakyReLU switched on or off (`bn`, `relu` of IGEV).
    pub fn with(init: &Init, spec: ConvSpec<N>, bn: bool, relu: bool) -> Self {
        let conv = spec.no_bias().build(&init.sub("conv"));
        let bn_module = BatchNorm::new(&init.sub("bn"), out_channels(&conv), N);
        Self {
            conv,
            bn: bn_module,
            use_bn: bn,
            relu,
        }
    }

    /// `x [B, Cin, spatial…]` → `[B, Cout, spatial′…]`.
    pub fn forward(&self, tape: &Tape<T>, x: &Var<T>) -> Var<T> {
        let mut y = self.conv.forward(tape, x);
        if self.use_bn {
            y = self.bn.forward(tape, &y);
        }
        if self.relu {
            y = y.leaky_relu(lit(LEAKY_SLOPE));
        }
        y
    }
}

impl<T: Float, const N: usize> Module<T> for BasicConv<T, N> {
    fn visit<'a>(&'a self, f: &mut dyn FnMut(Entry<'a, T>)) {
        self.conv.visit(f);
        self.bn.visit(f);
    }
}

/// IGEV `BasicConv_IN` in 2-D (spec §3.2): `conv (no bias) → [InstanceNorm if norm] →
/// [LeakyReLU(0.01) if relu]`; InstanceNorm has no parameters, so `conv.weight` is the only one.
pub struct BasicConvIn<T: Float> {
    /// The 2-D convolution, without bias (state_dict prefix `conv`).
    pub conv: Conv2d<T>,
    /// Whether the InstanceNorm (no affine parameters) is applied (IGEV's `IN`).
    pub use_in: bool,
    /// Whether the LeakyReLU(0.01) is applied (IGEV's `relu`).
    pub relu: bool,
}

impl<T: Float> BasicConvIn<T> {
    /// With InstanceNorm and LeakyReLU.
    pub fn new(init: &Init, spec: ConvSpec<2>) -> Self {
        Self::with(init, spec, true, true)
    }

    /// With the InstanceNorm (`IN` of IGEV) and the LeakyReLU switched on or off.
    pub fn with(init: &Init, spec: ConvSpec<2>, norm: bool, relu: bool) -> Self {
        Self {
            conv: spec.no_bias().build(&init.sub("conv")),
            use_in: norm,
            relu,
        }
    }

    /// `x [B, Cin, H, W]` → `[B, Cout, H′, W′]`.
    pub fn forward(&self, tape: &Tape<T>, x: &Var<T>) -> Var<T> {
        let mut y = self.conv.forward(tape, x);
        if self.use_in {
            y = y.instance_norm2d(None, None);
        }
        if self.relu {
            y = y.leaky_relu(lit(LEAKY_SLOPE));
        }
        y
    }
}

impl<T: Float> Module<T> for BasicConvIn<T> {
    fn visit<'a>(&'a self, f: &mut dyn FnMut(Entry<'a, T>)) {
        self.conv.visit(f);
    }
}

/// The first conv of a `Conv2x`: `in → out` at stride 2, a transposed 4x4 (`deconv`, doubling
/// the size) or a 3x3 (halving it), padding 1.
fn conv2x_first(cin: usize, cout: usize, deconv: bool) -> ConvSpec<2> {
    match deconv {
        true => ConvSpec::new(cin, cout, 4)
            .stride(2)
            .padding(1)
            .transposed(),
        false => ConvSpec::new(cin, cout, 3).stride(2).padding(1),
    }
}

/// `cat[x resized to the skip's size if it differs (nearest), skip]` along channels.
fn merge_with_skip<T: Float>(x: &Var<T>, skip: &Var<T>) -> Var<T> {
    let (size, target) = (&x.shape()[2..], &skip.shape()[2..]);
    let x = match size == target {
        true => x.clone(),
        false => x.interpolate_nearest(target[0], target[1]),
    };
    Var::concat(&[&x, skip], 1)
}

/// IGEV `Conv2x` in 2-D with concat and keep-concat on (spec §3.3, every IGEV use):
/// `conv2(cat[conv1(x), skip])`, both `BasicConv` with BatchNorm and LeakyReLU; the output has
/// `2·out` channels. (IGEV's `is_3d` variant is never used by the network and is not offered.)
pub struct Conv2x<T: Float> {
    /// The stride-2 `in → out` conv, transposed 4x4 (upsampling) or 3x3 (downsampling), applied to
    /// `x` (state_dict prefix `conv1`).
    pub conv1: BasicConv2d<T>,
    /// The 3x3 `2·out → 2·out` conv over `cat[conv1(x), skip]` (state_dict prefix `conv2`).
    pub conv2: BasicConv2d<T>,
}

impl<T: Float> Conv2x<T> {
    /// `Conv2x(in, out, deconv)`: `conv1` = `in → out` (see `conv2x_first`), `conv2` =
    /// 3x3 `2·out → 2·out`.
    pub fn new(init: &Init, cin: usize, cout: usize, deconv: bool) -> Self {
        Self {
            conv1: BasicConv::new(&init.sub("conv1"), conv2x_first(cin, cout, deconv)),
            conv2: BasicConv::new(
                &init.sub("conv2"),
                ConvSpec::new(2 * cout, 2 * cout, 3).padding(1),
            ),
        }
    }

    /// `x [B, in, h, w]` and `skip [B, out, H, W]` → `[B, 2·out, H, W]`.
    pub fn forward(&self, tape: &Tape<T>, x: &Var<T>, skip: &Var<T>) -> Var<T> {
        let up = self.conv1.forward(tape, x);
        self.conv2.forward(tape, &merge_with_skip(&up, skip))
    }
}

impl<T: Float> Module<T> for Conv2x<T> {
    fn visit<'a>(&'a self, f: &mut dyn FnMut(Entry<'a, T>)) {
        self.conv1.visit(f);
        self.conv2.visit(f);
    }
}

/// IGEV `Conv2x_IN`: [`Conv2x`] with `BasicConv_IN` (InstanceNorm, no norm parameters).
pub struct Conv2xIn<T: Float> {
    /// The stride-2 `in → out` conv, transposed 4x4 (upsampling) or 3x3 (downsampling), applied to
    /// `x` (state_dict prefix `conv1`).
    pub conv1: BasicConvIn<T>,
    /// The 3x3 `2·out → 2·out` conv over `cat[conv1(x), skip]` (state_dict prefix `conv2`).
    pub conv2: BasicConvIn<T>,
}

impl<T: Float> Conv2xIn<T> {
    /// `Conv2x_IN(in, out, deconv)`.
    pub fn new(init: &Init, cin: usize, cout: usize, deconv: bool) -> Self {
        Self {
            conv1: BasicConvIn::new(&init.sub("conv1"), conv2x_first(cin, cout, deconv)),
            conv2: BasicConvIn::new(
                &init.sub("conv2"),
                ConvSpec::new(2 * cout, 2 * cout, 3).padding(1),
            ),
        }
    }

    /// `x [B, in, h, w]` and `skip [B, out, H, W]` → `[B, 2·out, H, W]`.
    pub fn forward(&self, tape: &Tape<T>, x: &Var<T>, skip: &Var<T>) -> Var<T> {
        let up = self.conv1.forward(tape, x);
        self.conv2.forward(tape, &merge_with_skip(&up, skip))
    }
}

impl<T: Float> Module<T> for Conv2xIn<T> {
    fn visit<'a>(&'a self, f: &mut dyn FnMut(Entry<'a, T>)) {
        self.conv1.visit(f);
        self.conv2.visit(f);
    }
}

/// The normalisation of RAFT-Stereo's blocks (`norm_fn`; `'group'` and `'instance'`, which
/// IGEV and DMIO do not use, are not offered).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NormFn {
    /// `nn.BatchNorm2d` (IGEV's context encoder).
    Batch,
    /// No normalisation (`nn.Sequential()`).
    None,
}

/// How the convs of a residual or bottleneck block are initialised (spec §18.5).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BlockInit {
    /// PyTorch's defaults (the blocks as RAFT-Stereo builds them).
    TorchDefault,
    /// Weights normal with `std = √(2 / (Cout·k·k))`, biases PyTorch's default: what the
    /// context encoder applies to all of its convs afterwards.
    KaimingFanOut,
}

impl BlockInit {
    fn conv(self, cin: usize, cout: usize, kernel: usize) -> ConvSpec<2> {
        let spec = ConvSpec::new(cin, cout, kernel).padding(kernel / 2);
        match self {
            BlockInit::TorchDefault => spec,
            BlockInit::KaimingFanOut => spec.weight_init(fan_out_normal(cout, kernel * kernel, 1)),
        }
    }
}

/// One norm of a RAFT-Stereo block.
pub enum BlockNorm<T: Float> {
    /// `nn.BatchNorm2d` over the block's channels.
    Batch(BatchNorm<T>),
    /// No normalisation: the identity, no parameters.
    None,
}

impl<T: Float> BlockNorm<T> {
    fn new(init: &Init, kind: NormFn, channels: usize) -> Self {
        match kind {
            NormFn::Batch => BlockNorm::Batch(BatchNorm::new(init, channels, 2)),
            NormFn::None => BlockNorm::None,
        }
    }

    fn forward(&self, tape: &Tape<T>, x: &Var<T>) -> Var<T> {
        match self {
            BlockNorm::Batch(bn) => bn.forward(tape, x),
            BlockNorm::None => x.clone(),
        }
    }

    /// The parameters and buffers again under `names` (`weight`, `bias`, `running_mean`,
    /// `running_var` of the second scope), as [`Entry::Alias`]; nothing without a BatchNorm.
    fn visit_alias<'a>(&'a self, names: &[String; 4], f: &mut dyn FnMut(Entry<'a, T>)) {
        if let BlockNorm::Batch(bn) = self {
            let alias = |i: usize, e: Entry<'a, T>| Entry::Alias(names[i].clone(), Box::new(e));
            f(alias(0, Entry::Param(&bn.weight)));
            f(alias(1, Entry::Param(&bn.bias)));
            f(alias(2, Entry::Buffer(&bn.running_mean)));
            f(alias(3, Entry::Buffer(&bn.running_var)));
        }
    }
}

impl<T: Float> Module<T> for BlockNorm<T> {
    fn visit<'a>(&'a self, f: &mut dyn FnMut(Entry<'a, T>)) {
        if let BlockNorm::Batch(bn) = self {
            bn.visit(f)
        }
    }
}

/// `ReLU(norm(conv(x)))`: one stage of a residual or bottleneck block.
fn conv_norm_relu<T: Float>(
    tape: &Tape<T>,
    conv: &Conv2d<T>,
    norm: &BlockNorm<T>,
    x: &Var<T>,
) -> Var<T> {
    norm.forward(tape, &conv.forward(tape, x)).relu()
}

/// A block's output `ReLU(shortcut(x) + y)`, the shortcut being the identity when `downsample`
/// is `None`.
fn add_shortcut<T: Float>(
    tape: &Tape<T>,
    downsample: Option<&Shortcut<T>>,
    x: &Var<T>,
    y: &Var<T>,
) -> Var<T> {
    match downsample {
        Some(d) => d.forward(tape, x).add(y).relu(),
        None => x.add(y).relu(),
    }
}

/// The projection shortcut of a block: `downsample.0` = Conv1x1(in → out, stride s, with bias),
/// `downsample.1` = the block's last norm, which PyTorch registers twice (as `norm3` in a
/// residual block, `norm4` in a bottleneck block), so its tensors are listed under both names.
pub struct Shortcut<T: Float> {
    /// The 1x1 `in → out` conv of stride s, with bias (state_dict prefix `downsample.0`).
    pub conv: Conv2d<T>,
    /// The block's last norm, listed under its own name (`norm3` / `norm4`) and as `downsample.1`.
    pub norm: BlockNorm<T>,
    alias_names: [String; 4],
}

impl<T: Float> Shortcut<T> {
    /// The conv in `init.downsample.0`; `norm` (built by the caller under its own name) is also
    /// listed as `init.downsample.1`.
    fn new(init: &Init, spec: ConvSpec<2>, norm: BlockNorm<T>) -> Self {
        let scope = init.sub("downsample");
        let alias = scope.sub(1);
        Self {
            conv: spec.build(&scope.sub(0)),
            norm,
            alias_names: ["weight", "bias", "running_mean", "running_var"].map(|l| alias.name(l)),
        }
    }

    fn forward(&self, tape: &Tape<T>, x: &Var<T>) -> Var<T> {
        self.norm.forward(tape, &self.conv.forward(tape, x))
    }

    /// The shared norm under its own name, then `downsample.0`, then the aliases: the order of
    /// PyTorch's state_dict (the norm attribute is registered before `downsample`).
    fn visit_with_norm<'a>(&'a self, f: &mut dyn FnMut(Entry<'a, T>)) {
        self.norm.visit(f);
        self.conv.visit(f);
        self.norm.visit_alias(&self.alias_names, f);
    }
}

/// RAFT-Stereo `ResidualBlock` (spec §3.4):
/// `y = ReLU(N2(conv2(ReLU(N1(conv1(x))))))`, `out = ReLU(shortcut(x) + y)`, conv1 3x3 stride s,
/// conv2 3x3, both with bias; the shortcut is the identity when `s = 1` and `in = out`, else
/// [`Shortcut`] with `norm3`.
pub struct ResidualBlock<T: Float> {
    /// The first 3x3 conv `in → out`, stride s, with bias (state_dict prefix `conv1`).
    pub conv1: Conv2d<T>,
    /// The second 3x3 conv `out → out`, stride 1, with bias (state_dict prefix `conv2`).
    pub conv2: Conv2d<T>,
    /// The norm after `conv1` (state_dict prefix `norm1`).
    pub norm1: BlockNorm<T>,
    /// The norm after `conv2` (state_dict prefix `norm2`).
    pub norm2: BlockNorm<T>,
    /// The projection shortcut (with `norm3`), present iff `s ≠ 1` or `in ≠ out`; `None` means the
    /// identity.
    pub downsample: Option<Shortcut<T>>,
}

impl<T: Float> ResidualBlock<T> {
    /// `ResidualBlock(in, out, norm_fn, stride)`.
    pub fn new(
        init: &Init,
        cin: usize,
        cout: usize,
        stride: usize,
        norm: NormFn,
        weights: BlockInit,
    ) -> Self {
        let conv1 = weights
            .conv(cin, cout, 3)
            .stride(stride)
            .build(&init.sub("conv1"));
        let conv2 = weights.conv(cout, cout, 3).build(&init.sub("conv2"));
        let norm1 = BlockNorm::new(&init.sub("norm1"), norm, cout);
        let norm2 = BlockNorm::new(&init.sub("norm2"), norm, cout);
        let downsample = (stride != 1 || cin != cout).then(|| {
            let norm3 = BlockNorm::new(&init.sub("norm3"), norm, cout);
            Shortcut::new(init, weights.conv(cin, cout, 1).stride(stride), norm3)
        });
        Self {
            conv1,
            conv2,
            norm1,
            norm2,
            downsample,
        }
    }

    /// `x [B, in, H, W]` → `[B, out, H/s, W/s]`.
    pub fn forward(&self, tape: &Tape<T>, x: &Var<T>) -> Var<T> {
        let y = conv_norm_relu(tape, &self.conv1, &self.norm1, x);
        let y = conv_norm_relu(tape, &self.conv2, &self.norm2, &y);
        add_shortcut(tape, self.downsample.as_ref(), x, &y)
    }
}

impl<T: Float> Module<T> for ResidualBlock<T> {
    fn visit<'a>(&'a self, f: &mut dyn FnMut(Entry<'a, T>)) {
        self.conv1.visit(f);
        self.conv2.visit(f);
        self.norm1.visit(f);
        self.norm2.visit(f);
        if let Some(d) = &self.downsample {
            d.visit_with_norm(f);
        }
    }
}

/// RAFT-Stereo `BottleneckBlock`: `y = ReLU(N3(conv3(ReLU(N2(conv2(ReLU(N1(conv1(x)))))))))`,
/// `out = ReLU(shortcut(x) + y)` with conv1 1x1 `in → out/4`, conv2 3x3 stride s `out/4 → out/4`,
/// conv3 1x1 `out/4 → out`, all with bias. The shortcut is [`Shortcut`] with `norm4` when
/// `s ≠ 1` or `in ≠ out` (RAFT-Stereo tests only `s ≠ 1`; its stride-1 blocks all have
/// `in = out`, where both rules agree), else the identity.
pub struct BottleneckBlock<T: Float> {
    /// The 1x1 conv `in → out/4`, with bias (state_dict prefix `conv1`).
    pub conv1: Conv2d<T>,
    /// The 3x3 conv `out/4 → out/4`, stride s, with bias (state_dict prefix `conv2`).
    pub conv2: Conv2d<T>,
    /// The 1x1 conv `out/4 → out`, with bias (state_dict prefix `conv3`).
    pub conv3: Conv2d<T>,
    /// The norm after `conv1`, over `out/4` channels (state_dict prefix `norm1`).
    pub norm1: BlockNorm<T>,
    /// The norm after `conv2`, over `out/4` channels (state_dict prefix `norm2`).
    pub norm2: BlockNorm<T>,
    /// The norm after `conv3`, over `out` channels (state_dict prefix `norm3`).
    pub norm3: BlockNorm<T>,
    /// The projection shortcut (with `norm4`), present iff `s ≠ 1` or `in ≠ out`; `None` means the
    /// identity.
    pub downsample: Option<Shortcut<T>>,
}

impl<T: Float> BottleneckBlock<T> {
    /// `BottleneckBlock(in, out, norm_fn, stride)`.
    pub fn new(
        init: &Init,
        cin: usize,
        cout: usize,
        stride: usize,
        norm: NormFn,
        weights: BlockInit,
    ) -> Self {
        let mid = cout / 4;
        assert!(
            mid > 0,
            "BottleneckBlock: out = {cout} channels leave none for out/4"
        );
        let conv1 = weights.conv(cin, mid, 1).build(&init.sub("conv1"));
        let conv2 = weights
            .conv(mid, mid, 3)
            .stride(stride)
            .build(&init.sub("conv2"));
        let conv3 = weights.conv(mid, cout, 1).build(&init.sub("conv3"));
        let norm1 = BlockNorm::new(&init.sub("norm1"), norm, mid);
        let norm2 = BlockNorm::new(&init.sub("norm2"), norm, mid);
        let norm3 = BlockNorm::new(&init.sub("norm3"), norm, cout);
        let downsample = (stride != 1 || cin != cout).then(|| {
            let norm4 = BlockNorm::new(&init.sub("norm4"), norm, cout);
            Shortcut::new(init, weights.conv(cin, cout, 1).stride(stride), norm4)
        });
        Self {
            conv1,
            conv2,
            conv3,
            norm1,
            norm2,
            norm3,
            downsample,
        }
    }

    /// `x [B, in, H, W]` → `[B, out, H/s, W/s]`.
    pub fn forward(&self, tape: &Tape<T>, x: &Var<T>) -> Var<T> {
        let y = conv_norm_relu(tape, &self.conv1, &self.norm1, x);
        let y = conv_norm_relu(tape, &self.conv2, &self.norm2, &y);
        let y = conv_norm_relu(tape, &self.conv3, &self.norm3, &y);
        add_shortcut(tape, self.downsample.as_ref(), x, &y)
    }
}

impl<T: Float> Module<T> for BottleneckBlock<T> {
    fn visit<'a>(&'a self, f: &mut dyn FnMut(Entry<'a, T>)) {
        self.conv1.visit(f);
        self.conv2.visit(f);
        self.conv3.visit(f);
        self.norm1.visit(f);
        self.norm2.visit(f);
        self.norm3.visit(f);
        if let Some(d) = &self.downsample {
            d.visit_with_norm(f);
        }
    }
}

/// IGEV `FeatureAtt(cv_chan, feat_chan)` (spec §3.5): the excitation
/// `a = feat_att.1(feat_att.0(F))` with `feat_att.0` = BasicConv 1x1 `Cf → Cf/2` (BatchNorm2d,
/// LeakyReLU) and `feat_att.1` = Conv1x1 `Cf/2 → Cv` with bias; `V′ = sigmoid(a) ⊙ V`, `a`
/// broadcast over the disparity axis. Like the torch module, it owns the `feat_att` scope: built
/// in scope `s`, its names are `s.feat_att.0.conv.weight`, `s.feat_att.0.bn.*`,
/// `s.feat_att.1.{weight,bias}`.
pub struct FeatureAtt<T: Float> {
    /// The BasicConv 1x1 `Cf → Cf/2` with BatchNorm2d and LeakyReLU (state_dict prefix
    /// `feat_att.0`).
    pub reduce: BasicConv2d<T>,
    /// The 1x1 conv `Cf/2 → Cv` with bias, giving the excitation logits `a` (state_dict prefix
    /// `feat_att.1`).
    pub expand: Conv2d<T>,
}

impl<T: Float> FeatureAtt<T> {
    /// `FeatureAtt(cv_chan, feat_chan)`.
    pub fn new(init: &Init, cv_chan: usize, feat_chan: usize) -> Self {
        let scope = init.sub("feat_att");
        Self {
            reduce: BasicConv::new(&scope.sub(0), ConvSpec::new(feat_chan, feat_chan / 2, 1)),
            expand: ConvSpec::new(feat_chan / 2, cv_chan, 1).build(&scope.sub(1)),
        }
    }

    /// `cv [B, Cv, D, h, w]` excited by `feat [B, Cf, h, w]` → `[B, Cv, D, h, w]`.
    pub fn forward(&self, tape: &Tape<T>, cv: &Var<T>, feat: &Var<T>) -> Var<T> {
        let a = self.expand.forward(tape, &self.reduce.forward(tape, feat));
        let s = a.shape().to_vec();
        let a = a.reshape(&[s[0], s[1], 1, s[2], s[3]]);
        a.sigmoid().mul(cv)
    }
}

impl<T: Float> Module<T> for FeatureAtt<T> {
    fn visit<'a>(&'a self, f: &mut dyn FnMut(Entry<'a, T>)) {
        self.reduce.visit(f);
        self.expand.visit(f);
    }
}
