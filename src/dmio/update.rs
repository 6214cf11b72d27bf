//! The update operator (spec §12; IGEV `BasicMultiUpdateBlock`; paper Eq. (14)–(16)): the
//! motion encoder (with DMIO's time embedding), the optional agent attention, three ConvGRU
//! levels with the T-GRU at 1/4, and the disparity and mask heads. In DMIO it is the velocity
//! network `v_θ(D_t, t)` of the bridge.

use super::config::Config;
use crate::autograd::{Tape, Var};
use crate::layers::agent_attention::AgentAttention;
use crate::layers::gru::{ConvGru, GateBiases};
use crate::layers::time_encoder::TimeEncoder;
use crate::layers::{Conv2d, ConvSpec, Entry, Init, Linear, Module};
use crate::tensor::{Float, Tensor};

/// `Conv(cin → cout, k×k, pad k/2, with bias)`.
fn conv<T: Float>(init: &Init, cin: usize, cout: usize, k: usize) -> Conv2d<T> {
    ConvSpec::new(cin, cout, k).padding(k / 2).build(init)
}

/// IGEV `BasicMotionEncoder` (spec §12.1) with DMIO's time projections (§12.2, Eq. (14)):
/// `a = ReLU(convc2(ReLU(convc1(G))))`, `b = ReLU(convd2(ReLU(convd1(δ))))`, with `t_e` projected
/// and added to both, `x = cat[ReLU(conv(cat[a, b])), δ]`.
pub struct MotionEncoder<T: Float> {
    /// `Conv(lookup → motion, 1×1)` on the geometry feature `G` (`convc1`).
    pub convc1: Conv2d<T>,
    /// `Conv(motion → motion, 3×3)`, the second conv of the geometry branch (`convc2`).
    pub convc2: Conv2d<T>,
    /// `Conv(1 → motion, 7×7, pad 3)` on the disparity `δ` (`convd1`).
    pub convd1: Conv2d<T>,
    /// `Conv(motion → motion, 3×3)`, the second conv of the disparity branch (`convd2`).
    pub convd2: Conv2d<T>,
    /// The fusion `Conv(2·motion → hidden − 1, 3×3)` on `cat[a, b]`; `δ` is appended as the last
    /// channel (`conv`).
    pub conv: Conv2d<T>,
    /// `time_proj_c`, `time_proj_d`: `Linear(hidden → motion)`, zero-initialised (spec §18.5).
    pub time_proj: Option<(Linear<T>, Linear<T>)>,
}

impl<T: Float> MotionEncoder<T> {
    /// For `lookup` geometry channels, branch width `motion`, output `hidden` channels.
    pub fn new(init: &Init, lookup: usize, motion: usize, hidden: usize, time: bool) -> Self {
        Self {
            convc1: conv(&init.sub("convc1"), lookup, motion, 1),
            convc2: conv(&init.sub("convc2"), motion, motion, 3),
            convd1: conv(&init.sub("convd1"), 1, motion, 7),
            convd2: conv(&init.sub("convd2"), motion, motion, 3),
            conv: conv(&init.sub("conv"), 2 * motion, hidden - 1, 3),
            time_proj: time.then(|| {
                (
                    Linear::zeros(&init.sub("time_proj_c"), hidden, motion),
                    Linear::zeros(&init.sub("time_proj_d"), hidden, motion),
                )
            }),
        }
    }

    /// `disp [B, 1, h, w]` (data), `geo [B, lookup, h, w]`, `t_e [B, hidden]` → `[B, hidden, h, w]`.
    pub fn forward(
        &self,
        tape: &Tape<T>,
        disp: &Var<T>,
        geo: &Var<T>,
        t_e: Option<&Var<T>>,
    ) -> Var<T> {
        let mut a = self
            .convc2
            .forward(tape, &self.convc1.forward(tape, geo).relu())
            .relu();
        let mut b = self
            .convd2
            .forward(tape, &self.convd1.forward(tape, disp).relu())
            .relu();
        if let (Some((pc, pd)), Some(t)) = (&self.time_proj, t_e) {
            let broadcast = |p: &Var<T>| p.reshape(&[p.shape()[0], p.shape()[1], 1, 1]);
            a = a.add(&broadcast(&pc.forward(tape, t)));
            b = b.add(&broadcast(&pd.forward(tape, t)));
        }
        let m = self.conv.forward(tape, &Var::concat(&[&a, &b], 1)).relu();
        Var::concat(&[&m, disp], 1)
    }
}

impl<T: Float> Module<T> for MotionEncoder<T> {
    fn visit<'a>(&'a self, f: &mut dyn FnMut(Entry<'a, T>)) {
        for c in [
            &self.convc1,
            &self.convc2,
            &self.convd1,
            &self.convd2,
            &self.conv,
        ] {
            c.visit(f);
        }
        if let Some((pc, pd)) = &self.time_proj {
            pc.visit(f);
            pd.visit(f);
        }
    }
}

/// The hidden states of the three GRU levels, finest first: `[h04, h08, h16]`.
pub type Hidden<T> = [Var<T>; 3];

/// What one application of the update block produces.
pub struct UpdateOutput<T: Float> {
    /// `Δ` (IGEV) or `v` (DMIO), `[B, 1, h, w]`.
    pub delta: Var<T>,
    /// The mask feature for the upsampler, `[B, mask, h, w]`.
    pub mask_feature: Var<T>,
}

/// IGEV `BasicMultiUpdateBlock` with DMIO's additions (spec §12.5–12.7, §13).
pub struct UpdateBlock<T: Float> {
    /// The motion encoder giving `x_k`, Eq. (14) (state_dict prefix `update_block.encoder`).
    pub encoder: MotionEncoder<T>,
    /// The 1/4 ConvGRU, the T-GRU of Eq. (16) when given `t_e`; input `[x_k, interp(h08)]`
    /// (`update_block.gru04`).
    pub gru04: ConvGru<T>,
    /// The 1/8 ConvGRU; input `[pool2x(h04), interp(h16)]` (`update_block.gru08`).
    pub gru08: ConvGru<T>,
    /// The 1/16 ConvGRU; input `pool2x(h08)` (`update_block.gru16`).
    pub gru16: ConvGru<T>,
    /// `disp_head.conv1` (`hidden → head`, 3×3), ReLU, `disp_head.conv2` (`head → 1`, 3×3): `Δ` or
    /// `v` from `h04` (spec §12.7).
    pub disp_head: (Conv2d<T>, Conv2d<T>),
    /// `Conv(hidden → mask, 3×3)`, then ReLU: the upsampler's mask feature
    /// (`update_block.mask_feat_4.0`).
    pub mask_feat_4: Conv2d<T>,
    /// The time encoder `t ↦ t_e [B, hidden]` (spec §13; `update_block.time_encoder`); `None`
    /// without `Config::time_encoder`.
    pub time_encoder: Option<TimeEncoder<T>>,
    /// Agent attention on the motion feature, Eq. (15) (spec §12.3; `update_block.agent_att`);
    /// `None` without `Config::agent_attention`.
    pub agent_att: Option<AgentAttention<T>>,
}

/// IGEV's `pool2x`: 3×3 average pool, stride 2, pad 1, padding counted.
fn pool2x<T: Float>(x: &Var<T>) -> Var<T> {
    x.avg_pool2d([3, 3], [2, 2], [1, 1])
}

/// IGEV's `interp`: bilinear resize with `align_corners = True` to the size of `like`.
fn interp<T: Float>(x: &Var<T>, like: &Var<T>) -> Var<T> {
    x.interpolate_bilinear(like.shape()[2], like.shape()[3], true)
}

impl<T: Float> UpdateBlock<T> {
    /// The update block of `config`, named in `init`'s scope (`update_block`).
    pub fn new(init: &Init, config: &Config, lookup: usize) -> Self {
        let (hd, w) = (config.hidden(), &config.widths);
        let time = config.time_encoder;
        Self {
            encoder: MotionEncoder::new(&init.sub("encoder"), lookup, w.motion, hd, time),
            gru04: ConvGru::new(&init.sub("gru04"), hd, 2 * hd),
            gru08: ConvGru::new(&init.sub("gru08"), hd, 2 * hd),
            gru16: ConvGru::new(&init.sub("gru16"), hd, hd),
            disp_head: (
                conv(&init.sub("disp_head").sub("conv1"), hd, w.head, 3),
                conv(&init.sub("disp_head").sub("conv2"), w.head, 1, 3),
            ),
            mask_feat_4: conv(&init.sub("mask_feat_4").sub(0), hd, w.mask, 3),
            time_encoder: time
                .then(|| TimeEncoder::new(&init.sub("time_encoder"), hd, w.time_hidden, true)),
            agent_att: config
                .agent_attention
                .then(|| AgentAttention::new(&init.sub("agent_att"), hd, w.heads, w.agent_grid)),
        }
    }

    /// The time embedding `t_e [B, hidden]` for the times of the batch, if this block has a
    /// time encoder.
    pub fn time_embedding(&self, tape: &Tape<T>, times: &[f64]) -> Option<Var<T>> {
        self.time_encoder.as_ref().map(|te| te.forward(tape, times))
    }

    /// One iteration (spec §12.5): `gru16`, `gru08`, the motion encoder (+ agent attention),
    /// `gru04` (the T-GRU when `t_e` is given), then the heads. `hidden` is updated in place;
    /// `gates[l]` are the context biases of level `l`; `disp` is the current disparity (data).
    pub fn forward(
        &self,
        tape: &Tape<T>,
        hidden: &mut Hidden<T>,
        gates: &[[Var<T>; 3]; 3],
        geo: &Var<T>,
        disp: &Tensor<T>,
        t_e: Option<&Var<T>>,
    ) -> UpdateOutput<T> {
        let biases = |l: usize| GateBiases {
            cz: &gates[l][0],
            cr: &gates[l][1],
            cq: &gates[l][2],
        };
        let pooled08 = pool2x(&hidden[1]);
        hidden[2] = self
            .gru16
            .forward(tape, &hidden[2], &[&pooled08], biases(2), None);
        let (pooled04, up16) = (pool2x(&hidden[0]), interp(&hidden[2], &hidden[1]));
        hidden[1] = self
            .gru08
            .forward(tape, &hidden[1], &[&pooled04, &up16], biases(1), None);
        let disp = Var::constant(disp.clone());
        let mut motion = self.encoder.forward(tape, &disp, geo, t_e);
        if let Some(aa) = &self.agent_att {
            motion = aa.forward(tape, &motion);
        }
        let up08 = interp(&hidden[1], &hidden[0]);
        hidden[0] = self
            .gru04
            .forward(tape, &hidden[0], &[&motion, &up08], biases(0), t_e);
        let (head1, head2) = &self.disp_head;
        UpdateOutput {
            delta: head2.forward(tape, &head1.forward(tape, &hidden[0]).relu()),
            mask_feature: self.mask_feat_4.forward(tape, &hidden[0]).relu(),
        }
    }
}

impl<T: Float> Module<T> for UpdateBlock<T> {
    fn visit<'a>(&'a self, f: &mut dyn FnMut(Entry<'a, T>)) {
        self.encoder.visit(f);
        self.gru04.visit(f);
        self.gru08.visit(f);
        self.gru16.visit(f);
        self.disp_head.0.visit(f);
        self.disp_head.1.visit(f);
        self.mask_feat_4.visit(f);
        self.time_encoder.visit(f);
        self.agent_att.visit(f);
    }
}
