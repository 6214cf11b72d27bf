//! Convolution modules, normal and transposed, 2-D and 3-D (PyTorch `nn.Conv2d`, `nn.Conv3d`,
//! `nn.ConvTranspose2d`, `nn.ConvTranspose3d`): a weight, an optional bias, fixed arguments.

use super::module::{Entry, Init, Module};
use crate::autograd::{Param, Tape, Var};
use crate::tensor::conv::ConvArgs;
use crate::tensor::Float;

/// How a convolution's weight is initialised (spec §18.5).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum WeightInit {
    /// PyTorch's default: uniform in `±1/√fan_in` (kaiming-uniform with `a = √5`).
    TorchDefault,
    /// Normal with a given standard deviation (timm's MobileNet, IGEV's context encoder).
    Normal {
        /// Standard deviation of the weights (mean 0), e.g. from `blocks::fan_out_normal`.
        std: f64,
    },
    /// All zeros (the DMIO additions that start out as identities).
    Zeros,
}

/// A convolution over `N` spatial axes: `weight [Cout, Cin/groups, k…]` (transposed:
/// `[Cin, Cout/groups, k…]`), `bias [Cout]`.
pub struct Conv<T: Float, const N: usize> {
    /// The kernel, `[Cout, Cin/groups, k…]` (transposed: `[Cin, Cout/groups, k…]`); state_dict name
    /// `weight`.
    pub weight: Param<T>,
    /// The per-output-channel bias `[Cout]` (state_dict name `bias`); `None` for `bias=False`.
    pub bias: Option<Param<T>>,
    /// Stride, padding, dilation, output padding and groups, fixed at construction.
    pub args: ConvArgs<N>,
    /// True for a transposed convolution (`nn.ConvTranspose2d`/`3d`).
    pub transposed: bool,
}

/// `nn.Conv2d` / `nn.ConvTranspose2d`.
pub type Conv2d<T> = Conv<T, 2>;
/// `nn.Conv3d` / `nn.ConvTranspose3d`.
pub type Conv3d<T> = Conv<T, 3>;

/// The description of a convolution to build: `ConvSpec::new(cin, cout, k).stride(2).build(&init)`.
#[derive(Clone, Copy, Debug)]
pub struct ConvSpec<const N: usize> {
    cin: usize,
    cout: usize,
    kernel: usize,
    args: ConvArgs<N>,
    bias: bool,
    transposed: bool,
    weight_init: WeightInit,
    zero_bias: bool,
}

impl<const N: usize> ConvSpec<N> {
    /// A `cin → cout` convolution with a cubic kernel of side `kernel`, stride 1, no padding,
    /// with bias, PyTorch's default initialisation.
    pub fn new(cin: usize, cout: usize, kernel: usize) -> Self {
        Self {
            cin,
            cout,
            kernel,
            args: ConvArgs::new(),
            bias: true,
            transposed: false,
            weight_init: WeightInit::TorchDefault,
            zero_bias: false,
        }
    }

    /// The same stride on every axis.
    pub fn stride(mut self, s: usize) -> Self {
        self.args = self.args.stride(s);
        self
    }

    /// The same zero padding on every axis.
    pub fn padding(mut self, p: usize) -> Self {
        self.args = self.args.padding(p);
        self
    }

    /// The same spacing between kernel taps on every axis (`dilation=d`).
    pub fn dilation(mut self, d: usize) -> Self {
        self.args = self.args.dilation(d);
        self
    }

    /// The number of channel groups (`groups = cin` for a depthwise convolution).
    pub fn groups(mut self, g: usize) -> Self {
        self.args = self.args.groups(g);
        self
    }

    /// Without bias (`bias=False`).
    pub fn no_bias(mut self) -> Self {
        self.bias = false;
        self
    }

    /// A transposed convolution.
    pub fn transposed(mut self) -> Self {
        self.transposed = true;
        self
    }

    /// How the weight is initialised.
    pub fn weight_init(mut self, w: WeightInit) -> Self {
        self.weight_init = w;
        self
    }

    /// Weight and bias both zero (spec §18.5: the DMIO additions start out inactive).
    pub fn zero_init(mut self) -> Self {
        self.weight_init = WeightInit::Zeros;
        self.zero_bias = true;
        self
    }

    /// The module, with parameters `weight` and `bias` in `init`'s scope.
    pub fn build<T: Float>(self, init: &Init) -> Conv<T, N> {
        let groups = self.args.groups;
        assert!(
            self.cin.is_multiple_of(groups) && self.cout.is_multiple_of(groups),
            "ConvSpec: {} → {} channels do not split into {groups} groups",
            self.cin,
            self.cout
        );
        let taps = self.kernel.pow(N as u32);
        let (lead, per_group) = match self.transposed {
            false => (self.cout, self.cin / groups),
            true => (self.cin, self.cout / groups),
        };
        let mut shape = vec![lead, per_group];
        shape.extend([self.kernel; N]);
        // PyTorch's fan_in is `weight.size(1) · taps` for both kinds (spec §18.5).
        let fan_in = per_group * taps;
        let weight = match self.weight_init {
            WeightInit::TorchDefault => init.torch_default("weight", &shape, fan_in),
            WeightInit::Normal { std } => init.normal("weight", &shape, std),
            WeightInit::Zeros => init.zeros("weight", &shape),
        };
        let bias = self.bias.then(|| match self.zero_bias {
            true => init.zeros("bias", &[self.cout]),
            false => init.torch_default("bias", &[self.cout], fan_in),
        });
        Conv {
            weight,
            bias,
            args: self.args,
            transposed: self.transposed,
        }
    }
}

impl<T: Float, const N: usize> Conv<T, N> {
    /// `x [B, Cin, spatial…]` → `[B, Cout, spatial′…]`.
    pub fn forward(&self, tape: &Tape<T>, x: &Var<T>) -> Var<T> {
        let w = tape.param(&self.weight);
        let b = self.bias.as_ref().map(|b| tape.param(b));
        match self.transposed {
            false => x.conv_nd(&w, b.as_ref(), self.args),
            true => x.conv_transpose_nd(&w, b.as_ref(), self.args),
        }
    }
}

impl<T: Float, const N: usize> Module<T> for Conv<T, N> {
    fn visit<'a>(&'a self, f: &mut dyn FnMut(Entry<'a, T>)) {
        self.weight.visit(f);
        self.bias.visit(f);
    }
}

/// `nn.Linear`: `weight [out, in]`, `bias [out]`, applied to the last axis.
pub struct Linear<T: Float> {
    /// The matrix `[out, in]` (state_dict name `weight`).
    pub weight: Param<T>,
    /// The bias `[out]` (state_dict name `bias`); always present in the built modules.
    pub bias: Option<Param<T>>,
}

impl<T: Float> Linear<T> {
    /// `in → out` features with bias, PyTorch's default initialisation.
    pub fn new(init: &Init, inputs: usize, outputs: usize) -> Self {
        Self {
            weight: init.torch_default("weight", &[outputs, inputs], inputs),
            bias: Some(init.torch_default("bias", &[outputs], inputs)),
        }
    }

    /// `in → out` features with weight and bias zero (spec §18.5).
    pub fn zeros(init: &Init, inputs: usize, outputs: usize) -> Self {
        Self {
            weight: init.zeros("weight", &[outputs, inputs]),
            bias: Some(init.zeros("bias", &[outputs])),
        }
    }

    /// `x [..., in]` → `x·Wᵀ + b`, `[..., out]`.
    pub fn forward(&self, tape: &Tape<T>, x: &Var<T>) -> Var<T> {
        let w = tape.param(&self.weight);
        let y = x.matmul(&w.transpose(0, 1));
        match &self.bias {
            Some(b) => y.add(&tape.param(b)),
            None => y,
        }
    }
}

impl<T: Float> Module<T> for Linear<T> {
    fn visit<'a>(&'a self, f: &mut dyn FnMut(Entry<'a, T>)) {
        self.weight.visit(f);
        self.bias.visit(f);
    }
}
