//! The context network (spec §10; IGEV / RAFT-Stereo `MultiBasicEncoder` with
//! `n_downsample = 2`, and DMIO's attention-based context branch, paper Eq. (5)–(6)): from the
//! left image, the initial hidden states (tanh) and the GRU gate biases (from the ReLU context,
//! through the channel attention and SMISH in DMIO) at 1/4, 1/8 and 1/16.

use super::config::Config;
use crate::autograd::{Tape, Var};
use crate::layers::blocks::{fan_out_normal, BlockInit, NormFn, ResidualBlock};
use crate::layers::channel_attention::ContextAttention;
use crate::layers::{BatchNorm, Conv2d, ConvSpec, Entry, Init, Module};
use crate::tensor::Float;

/// A residual block with the context encoder's initialisation (spec §18.5).
fn block<T: Float>(init: &Init, cin: usize, cout: usize, stride: usize) -> ResidualBlock<T> {
    ResidualBlock::new(
        init,
        cin,
        cout,
        stride,
        NormFn::Batch,
        BlockInit::KaimingFanOut,
    )
}

/// A 3×3 conv with bias and the context encoder's fan-out normal weights.
fn head_conv<T: Float>(init: &Init, cin: usize, cout: usize) -> Conv2d<T> {
    ConvSpec::new(cin, cout, 3)
        .padding(1)
        .weight_init(fan_out_normal(cout, 9, 1))
        .build(init)
}

/// One output head of a level: an optional residual block, then a 3×3 conv (`outputs0X.i`).
pub struct Head<T: Float> {
    /// The residual block before the conv (`outputs0X.i.0`): at 1/4 and 1/8, `None` at 1/16.
    pub block: Option<ResidualBlock<T>>,
    /// The 3×3 output conv with bias (`outputs0X.i.1`; `outputs16.i` where there is no block).
    pub conv: Conv2d<T>,
}

impl<T: Float> Head<T> {
    fn new(init: &Init, width: usize, out: usize, with_block: bool) -> Self {
        match with_block {
            true => Self {
                block: Some(block(&init.sub(0), width, width, 1)),
                conv: head_conv(&init.sub(1), width, out),
            },
            false => Self {
                block: None,
                conv: head_conv(init, width, out),
            },
        }
    }

    fn forward(&self, tape: &Tape<T>, x: &Var<T>) -> Var<T> {
        let x = match &self.block {
            Some(b) => b.forward(tape, x),
            None => x.clone(),
        };
        self.conv.forward(tape, &x)
    }
}

impl<T: Float> Module<T> for Head<T> {
    fn visit<'a>(&'a self, f: &mut dyn FnMut(Entry<'a, T>)) {
        self.block.visit(f);
        self.conv.visit(f);
    }
}

/// `cnet` (spec §10.1): stem at full resolution, five residual stages, two heads per level
/// (index 0 hidden, index 1 context).
pub struct MultiBasicEncoder<T: Float> {
    /// `conv1`: `Conv(3 → c0, 7×7, stride 1, pad 3)` at full resolution (spec §10.1).
    pub conv1: Conv2d<T>,
    /// `norm1`: the BatchNorm after `conv1`, followed by ReLU.
    pub norm1: BatchNorm<T>,
    /// `layer1` … `layer5`, two blocks each.
    pub layers: Vec<[ResidualBlock<T>; 2]>,
    /// `outputs04`, `outputs08`, `outputs16`: `[hidden head, context head]`.
    pub outputs: Vec<[Head<T>; 2]>,
}

impl<T: Float> MultiBasicEncoder<T> {
    /// Widths `[c0, c1, c2]` (64, 96, 128 in IGEV); every head outputs `c2` channels.
    pub fn new(init: &Init, widths: [usize; 3]) -> Self {
        let [c0, c1, c2] = widths;
        let conv1 = ConvSpec::new(3, c0, 7)
            .padding(3)
            .weight_init(fan_out_normal(c0, 49, 1))
            .build(&init.sub("conv1"));
        let stages = [
            (c0, c0, 1),
            (c0, c1, 2),
            (c1, c2, 2),
            (c2, c2, 2),
            (c2, c2, 2),
        ];
        let layers = stages
            .iter()
            .enumerate()
            .map(|(i, &(cin, cout, s))| {
                let scope = init.sub(format!("layer{}", i + 1));
                [
                    block(&scope.sub(0), cin, cout, s),
                    block(&scope.sub(1), cout, cout, 1),
                ]
            })
            .collect();
        let outputs = ["outputs04", "outputs08", "outputs16"]
            .iter()
            .enumerate()
            .map(|(level, name)| {
                let scope = init.sub(name);
                [0, 1].map(|i| Head::new(&scope.sub(i), c2, c2, level < 2))
            })
            .collect();
        Self {
            conv1,
            norm1: BatchNorm::new(&init.sub("norm1"), c0, 2),
            layers,
            outputs,
        }
    }

    /// `image [B, 3, H, W]` → per level (1/4, 1/8, 1/16) the raw `[hidden, context]` head outputs.
    pub fn forward(&self, tape: &Tape<T>, image: &Var<T>) -> Vec<[Var<T>; 2]> {
        let mut x = self
            .norm1
            .forward(tape, &self.conv1.forward(tape, image))
            .relu();
        let run = |x: &Var<T>, stage: &[ResidualBlock<T>; 2]| {
            stage[1].forward(tape, &stage[0].forward(tape, x))
        };
        for stage in &self.layers[..3] {
            x = run(&x, stage);
        }
        let mut levels = Vec::with_capacity(3);
        for (level, heads) in self.outputs.iter().enumerate() {
            if level > 0 {
                x = run(&x, &self.layers[2 + level]);
            }
            levels.push([heads[0].forward(tape, &x), heads[1].forward(tape, &x)]);
        }
        levels
    }
}

impl<T: Float> Module<T> for MultiBasicEncoder<T> {
    fn visit<'a>(&'a self, f: &mut dyn FnMut(Entry<'a, T>)) {
        self.conv1.visit(f);
        self.norm1.visit(f);
        for stage in &self.layers {
            stage.iter().for_each(|b| b.visit(f));
        }
        for heads in &self.outputs {
            heads.iter().for_each(|h| h.visit(f));
        }
    }
}

/// The context network's results per level `l` (0: 1/4, 1: 1/8, 2: 1/16).
pub struct Context<T: Float> {
    /// Initial hidden states `tanh(outputs0X.0)`.
    pub hidden: [Var<T>; 3],
    /// The context features after ReLU (and the DMIO attention), before the gate convs.
    pub context: [Var<T>; 3],
    /// Gate biases `[c_z, c_r, c_q]` per level.
    pub gates: [[Var<T>; 3]; 3],
}

/// `cnet`, the optional `context_att.l` and `context_zqr_convs.l` (spec §10, §20.4, §20.6).
pub struct ContextNetwork<T: Float> {
    /// The multi-level residual encoder (spec §10.1; state_dict prefix `cnet`).
    pub cnet: MultiBasicEncoder<T>,
    /// DMIO's channel attention of each level, 1/4 first (spec §10.2; prefix `context_att.l`);
    /// `None` with `Config::channel_attention` off.
    pub context_att: Option<Vec<ContextAttention<T>>>,
    /// Whether SMISH ends the context branch (`Config::smish`, paper Eq. (6)).
    pub smish: bool,
    /// Per level `Conv(hidden → 3·hidden, 3×3)` whose output splits into the gate biases
    /// `[c_z, c_r, c_q]` (prefix `context_zqr_convs.l`).
    pub context_zqr_convs: Vec<Conv2d<T>>,
}

impl<T: Float> ContextNetwork<T> {
    /// In the model's root scope (names `cnet.*`, `context_att.*`, `context_zqr_convs.*`).
    pub fn new(init: &Init, config: &Config) -> Self {
        let (w, hd) = (&config.widths, config.hidden());
        let cnet = MultiBasicEncoder::new(&init.sub("cnet"), w.context);
        let context_att = config.channel_attention.then(|| {
            (0..3)
                .map(|l| {
                    let scope = init.sub("context_att").sub(l);
                    ContextAttention::new(&scope, hd, w.heads, config.ffn)
                })
                .collect()
        });
        let context_zqr_convs = (0..3)
            .map(|l| {
                let scope = init.sub("context_zqr_convs").sub(l);
                ConvSpec::new(hd, 3 * hd, 3).padding(1).build(&scope)
            })
            .collect();
        Self {
            cnet,
            context_att,
            smish: config.smish,
            context_zqr_convs,
        }
    }

    /// The DMIO context branch of level `l` (spec §10.2, A31): `smish(CA(ReLU(raw)))`;
    /// `CA(ReLU(raw))` with SMISH off, `smish(ReLU(raw))` with the attention off, IGEV's
    /// `ReLU(raw)` with both off.
    fn context_branch(&self, tape: &Tape<T>, level: usize, raw: &Var<T>) -> Var<T> {
        let c = raw.relu();
        let Some(att) = &self.context_att else {
            return if self.smish { c.smish() } else { c };
        };
        let att = &att[level];
        if self.smish {
            return att.forward(tape, &c);
        }
        let x = att.ca.forward(tape, &c);
        match &att.ffn {
            Some(ffn) => ffn.forward(tape, &x),
            None => x,
        }
    }

    /// The left image (normalised) → hidden states, contexts and gate biases.
    pub fn forward(&self, tape: &Tape<T>, left: &Var<T>) -> Context<T> {
        let levels = self.cnet.forward(tape, left);
        let hidden = [0, 1, 2].map(|l| levels[l][0].tanh());
        let context = [0, 1, 2].map(|l| self.context_branch(tape, l, &levels[l][1]));
        let gates = [0, 1, 2].map(|l| {
            let zqr = self.context_zqr_convs[l].forward(tape, &context[l]);
            let c = zqr.shape()[1] / 3;
            let parts = zqr.split(&[c, c, c], 1);
            [parts[0].clone(), parts[1].clone(), parts[2].clone()]
        });
        Context {
            hidden,
            context,
            gates,
        }
    }
}

impl<T: Float> Module<T> for ContextNetwork<T> {
    fn visit<'a>(&'a self, f: &mut dyn FnMut(Entry<'a, T>)) {
        self.cnet.visit(f);
        self.context_att.visit(f);
        self.context_zqr_convs.visit(f);
    }
}
