//! DMIO's channel self-attention on the context branch (spec §10.2, §20.6): Restormer's MDTA with a
//! pre-LayerNorm and a residual ([`ChannelAttention`], Eq. (5)), Restormer's gated feed-forward
//! network ([`Gdfn`], optional) and the per-level module `context_att.l` that chains them and
//! applies SMISH ([`ContextAttention`], Eq. (6)).
//!
//! The attention matrix is `C/heads × C/heads` per head, so the cost is linear in the number of
//! pixels; only the depthwise 3×3 convolutions look at neighbouring pixels.

use super::conv::{Conv2d, ConvSpec};
use super::module::{Entry, Init, Module};
use super::norm::ChannelLayerNorm;
use crate::autograd::{Param, Tape, Var};
use crate::tensor::{lit, Float};

/// The smallest norm [`l2_normalize_last`] divides by (`F.normalize`'s `eps`, spec §1.2).
const NORM_EPS: f64 = 1e-12;

/// Restormer's expansion of the feed-forward width: `hidden = int(dim · 2.66)` (340 for 128).
pub const GDFN_EXPANSION: f64 = 2.66;

/// `v / max(‖v‖₂, 1e-12)` for every vector `v` along the last axis (`F.normalize(v, dim=-1)`).
pub fn l2_normalize_last<T: Float>(x: &Var<T>) -> Var<T> {
    let norm = x.mul(x).sum(&[-1], true).sqrt();
    x.div(&norm.clamp(lit(NORM_EPS), T::infinity()))
}

/// Restormer MDTA with a pre-LayerNorm and residual, Eq. (5):
/// `X̂ = X + W_p · Attention(Q̂, K̂, V)` on `LN(X)`, where per head
/// `Attention = softmax_rows(τ_h · Q̂_h K̂_hᵀ) V_h` over `C/heads` channel rows whose spatial
/// vectors are L2-normalised (spec §10.2 steps 1–7). Parameters, in state_dict order:
/// `norm1.body.weight/bias [C]`, `attn.temperature [heads, 1, 1]` (init 1), `attn.qkv.weight
/// [3C, C, 1, 1]`, `attn.qkv_dwconv.weight [3C, 1, 3, 3]`, `attn.project_out.weight [C, C, 1, 1]`
/// (zero-initialised, spec §18.5, so the block starts out as the identity).
pub struct ChannelAttention<T: Float> {
    /// The pre-LayerNorm over channels, with bias (state_dict prefix `norm1.body`).
    pub norm1: ChannelLayerNorm<T>,
    /// The per-head scale `τ_h` of the attention logits, `[heads, 1, 1]`, init 1 (state_dict name
    /// `attn.temperature`).
    pub temperature: Param<T>,
    /// The 1×1 conv `C → 3C` giving Q, K, V, without bias (state_dict prefix `attn.qkv`).
    pub qkv: Conv2d<T>,
    /// The depthwise 3×3 conv over the `3C` channels of `qkv`, without bias (state_dict prefix
    /// `attn.qkv_dwconv`).
    pub qkv_dwconv: Conv2d<T>,
    /// The output projection `W_p`, 1×1 `C → C`, without bias, zero-initialised (state_dict prefix
    /// `attn.project_out`).
    pub project_out: Conv2d<T>,
    /// Number of attention heads; each has `C/heads` channels.
    pub heads: usize,
}

impl<T: Float> ChannelAttention<T> {
    /// A block over `dim` channels split into `heads` heads, named in `init`'s scope (the
    /// Restormer transformer block, e.g. `context_att.0`).
    pub fn new(init: &Init, dim: usize, heads: usize) -> Self {
        assert!(
            heads > 0 && dim.is_multiple_of(heads),
            "ChannelAttention: {dim} channels do not split into {heads} heads"
        );
        let norm1 = ChannelLayerNorm::new(&init.sub("norm1").sub("body"), dim);
        let attn = init.sub("attn");
        Self {
            norm1,
            temperature: attn.ones("temperature", &[heads, 1, 1]),
            qkv: ConvSpec::new(dim, 3 * dim, 1)
                .no_bias()
                .build(&attn.sub("qkv")),
            qkv_dwconv: ConvSpec::new(3 * dim, 3 * dim, 3)
                .padding(1)
                .groups(3 * dim)
                .no_bias()
                .build(&attn.sub("qkv_dwconv")),
            project_out: ConvSpec::new(dim, dim, 1)
                .no_bias()
                .zero_init()
                .build(&attn.sub("project_out")),
            heads,
        }
    }

    /// `x [B, C, h, w]` → `x + project_out(O)`, same shape.
    pub fn forward(&self, tape: &Tape<T>, x: &Var<T>) -> Var<T> {
        let [b, c, h, w] = dims4("ChannelAttention", x.shape());
        let (heads, n) = (self.heads, h * w);
        let y = self.norm1.forward(tape, x);
        let qkv = self.qkv_dwconv.forward(tape, &self.qkv.forward(tape, &y));
        // [B, 3C, h, w] → Q, K, V, each [B, heads, C/heads, h·w].
        let per_head = |t: &Var<T>| t.reshape(&[b, heads, c / heads, n]);
        let parts = qkv.split(&[c, c, c], 1);
        let (q, k, v) = (
            per_head(&parts[0]),
            per_head(&parts[1]),
            per_head(&parts[2]),
        );
        let (q, k) = (l2_normalize_last(&q), l2_normalize_last(&k));
        let logits = q
            .matmul(&k.transpose(-2, -1))
            .mul(&tape.param(&self.temperature));
        let out = logits.softmax(-1).matmul(&v).reshape(&[b, c, h, w]);
        x.add(&self.project_out.forward(tape, &out))
    }
}

impl<T: Float> Module<T> for ChannelAttention<T> {
    fn visit<'a>(&'a self, f: &mut dyn FnMut(Entry<'a, T>)) {
        self.norm1.visit(f);
        self.temperature.visit(f);
        self.qkv.visit(f);
        self.qkv_dwconv.visit(f);
        self.project_out.visit(f);
    }
}

/// The gate `φ` of the feed-forward network.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Gate {
    /// Eq. (6), DMIO's choice.
    Smish,
    /// Exact GELU, Restormer's choice.
    Gelu,
}

impl Gate {
    fn apply<T: Float>(self, x: &Var<T>) -> Var<T> {
        match self {
            Gate::Smish => x.smish(),
            Gate::Gelu => x.gelu(),
        }
    }
}

/// Restormer's gated-Dconv feed-forward network with a pre-LayerNorm and residual (spec §10.2,
/// optional): `X + project_out(φ(U1) ⊙ U2)` with `[U1; U2] = dwconv(project_in(LN(X)))`.
/// Parameters, in state_dict order: `norm2.body.weight/bias [C]`, `ffn.project_in.weight
/// [2·hidden, C, 1, 1]`, `ffn.dwconv.weight [2·hidden, 1, 3, 3]`, `ffn.project_out.weight
/// [C, hidden, 1, 1]`, all without bias; `hidden = int(C · 2.66)`.
pub struct Gdfn<T: Float> {
    /// The pre-LayerNorm over channels, with bias (state_dict prefix `norm2.body`).
    pub norm2: ChannelLayerNorm<T>,
    /// The 1×1 conv `C → 2·hidden` giving `[U1; U2]`, without bias (state_dict prefix
    /// `ffn.project_in`).
    pub project_in: Conv2d<T>,
    /// The depthwise 3×3 conv over the `2·hidden` channels, without bias (state_dict prefix
    /// `ffn.dwconv`).
    pub dwconv: Conv2d<T>,
    /// The 1×1 conv `hidden → C` after the gating, without bias (state_dict prefix
    /// `ffn.project_out`).
    pub project_out: Conv2d<T>,
    /// The gate `φ` applied to `U1`.
    pub gate: Gate,
    /// The width of each half `U1`, `U2`: `int(C · 2.66)`.
    pub hidden: usize,
}

impl<T: Float> Gdfn<T> {
    /// The network over `dim` channels, named in `init`'s scope (the transformer block's: its
    /// parameters are `norm2.*` and `ffn.*` there).
    pub fn new(init: &Init, dim: usize, gate: Gate) -> Self {
        let hidden = (dim as f64 * GDFN_EXPANSION) as usize;
        let ffn = init.sub("ffn");
        Self {
            norm2: ChannelLayerNorm::new(&init.sub("norm2").sub("body"), dim),
            project_in: ConvSpec::new(dim, 2 * hidden, 1)
                .no_bias()
                .build(&ffn.sub("project_in")),
            dwconv: ConvSpec::new(2 * hidden, 2 * hidden, 3)
                .padding(1)
                .groups(2 * hidden)
                .no_bias()
                .build(&ffn.sub("dwconv")),
            project_out: ConvSpec::new(hidden, dim, 1)
                .no_bias()
                .build(&ffn.sub("project_out")),
            gate,
            hidden,
        }
    }

    /// `x [B, C, h, w]` → `x + project_out(φ(U1) ⊙ U2)`, same shape.
    pub fn forward(&self, tape: &Tape<T>, x: &Var<T>) -> Var<T> {
        let z = self.norm2.forward(tape, x);
        let u = self
            .dwconv
            .forward(tape, &self.project_in.forward(tape, &z));
        let halves = u.split(&[self.hidden, self.hidden], 1);
        let gated = self.gate.apply(&halves[0]).mul(&halves[1]);
        x.add(&self.project_out.forward(tape, &gated))
    }
}

impl<T: Float> Module<T> for Gdfn<T> {
    fn visit<'a>(&'a self, f: &mut dyn FnMut(Entry<'a, T>)) {
        self.norm2.visit(f);
        self.project_in.visit(f);
        self.dwconv.visit(f);
        self.project_out.visit(f);
    }
}

/// The context-branch module `context_att.l` of one level (spec §10.2, A16):
/// `smish(FFN(CA(c)))`, the FFN optional (off in the full model). The caller applies the ReLU
/// of the context head before it (A31).
pub struct ContextAttention<T: Float> {
    /// The channel self-attention block (its parameters are `norm1.*` and `attn.*` in the scope).
    pub ca: ChannelAttention<T>,
    /// The SMISH-gated feed-forward network (`norm2.*`, `ffn.*` in the scope), if enabled; `None`
    /// in the full model.
    pub ffn: Option<Gdfn<T>>,
}

impl<T: Float> ContextAttention<T> {
    /// `dim` channels, `heads` heads, with a SMISH-gated FFN if `ffn`; named in `init`'s scope.
    pub fn new(init: &Init, dim: usize, heads: usize, ffn: bool) -> Self {
        Self {
            ca: ChannelAttention::new(init, dim, heads),
            ffn: ffn.then(|| Gdfn::new(init, dim, Gate::Smish)),
        }
    }

    /// `c [B, C, h, w]` → `smish(FFN(CA(c)))`, same shape.
    pub fn forward(&self, tape: &Tape<T>, c: &Var<T>) -> Var<T> {
        let x = self.ca.forward(tape, c);
        let x = match &self.ffn {
            Some(ffn) => ffn.forward(tape, &x),
            None => x,
        };
        x.smish()
    }
}

impl<T: Float> Module<T> for ContextAttention<T> {
    fn visit<'a>(&'a self, f: &mut dyn FnMut(Entry<'a, T>)) {
        self.ca.visit(f);
        self.ffn.visit(f);
    }
}

/// The four axes of an NCHW map; panics naming `op` otherwise.
pub(crate) fn dims4(op: &str, shape: &[usize]) -> [usize; 4] {
    match *shape {
        [b, c, h, w] => [b, c, h, w],
        _ => panic!("{op}: expected a [B, C, H, W] map, got shape {shape:?}"),
    }
}
