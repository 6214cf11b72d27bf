//! DMIO's agent attention after the motion encoder (spec §12.3, §20.6, A15), Eq. (15):
//! `O^A = σ(Q Aᵀ) σ(A Kᵀ) V` with `σ` a softmax and agent tokens `A` pooled from `Q`, as a
//! pre-norm residual block `x + AA(LN(x))` on a `[B, C, h, w]` map whose pixels are the tokens
//! (row-major, index `y·w + x`).
//!
//! With `P²` agents the two attention matrices are `P² × n` and `n × P²`, so the cost is linear in
//! the number of pixels `n = h·w`.

use super::channel_attention::dims4;
use super::conv::{Conv2d, ConvSpec, Linear};
use super::module::{Entry, Init, Module};
use super::norm::ChannelLayerNorm;
use crate::autograd::{Param, Tape, Var};
use crate::tensor::{lit, Float};

/// Standard deviation of the position biases' initialisation (timm's `trunc_normal_(std=.02)`,
/// whose ±2 cut-offs are 100 standard deviations away: in effect untruncated, spec §12.3).
const BIAS_STD: f64 = 0.02;

/// Agent attention with a pre-LayerNorm and residual. Parameters, in state_dict order:
/// `norm.weight/bias [C]`, `q.weight [C, C]`, `q.bias [C]`, `kv.weight [2C, C]`, `kv.bias [2C]`
/// (k = rows `0..C`, v = rows `C..2C`), `an_bias`, `na_bias [heads, P², P, P]` (N(0, 0.02²)),
/// `dwc.weight [C, 1, 3, 3]`, `dwc.bias [C]`, `proj.weight [C, C]`, `proj.bias [C]`
/// (zero-initialised, spec §18.5, so the block starts out as the identity).
pub struct AgentAttention<T: Float> {
    /// The pre-LayerNorm over channels (state_dict prefix `norm`).
    pub norm: ChannelLayerNorm<T>,
    /// The query projection `C → C` (state_dict prefix `q`).
    pub q: Linear<T>,
    /// The joint key and value projection `C → 2C`: k = rows `0..C`, v = rows `C..2C` (state_dict
    /// prefix `kv`).
    pub kv: Linear<T>,
    /// The agent → pixel position bias `[heads, P², P, P]`, resized bilinearly to the map and added
    /// to the agent attention logits (state_dict name `an_bias`).
    pub an_bias: Param<T>,
    /// The pixel → agent position bias `[heads, P², P, P]`, resized bilinearly to the map and added
    /// to the query attention logits (state_dict name `na_bias`).
    pub na_bias: Param<T>,
    /// The depthwise 3×3 convolution of `v`, added to the attention output (state_dict prefix
    /// `dwc`).
    pub dwc: Conv2d<T>,
    /// The output projection `C → C`, zero-initialised (state_dict prefix `proj`).
    pub proj: Linear<T>,
    /// Number of attention heads; each has `C/heads` channels.
    pub heads: usize,
    /// The side `P` of the agent grid (`P²` agents; 7 in the model).
    pub pool: usize,
}

impl<T: Float> AgentAttention<T> {
    /// A block over `dim` channels, `heads` heads and a `pool × pool` agent grid, named in
    /// `init`'s scope (`update_block.agent_att`).
    pub fn new(init: &Init, dim: usize, heads: usize, pool: usize) -> Self {
        assert!(
            heads > 0 && dim.is_multiple_of(heads),
            "AgentAttention: {dim} channels do not split into {heads} heads"
        );
        assert!(
            pool > 0,
            "AgentAttention: the agent grid needs a positive side"
        );
        let bias_shape = [heads, pool * pool, pool, pool];
        Self {
            norm: ChannelLayerNorm::new(&init.sub("norm"), dim),
            q: Linear::new(&init.sub("q"), dim, dim),
            kv: Linear::new(&init.sub("kv"), dim, 2 * dim),
            an_bias: init.normal("an_bias", &bias_shape, BIAS_STD),
            na_bias: init.normal("na_bias", &bias_shape, BIAS_STD),
            dwc: ConvSpec::new(dim, dim, 3)
                .padding(1)
                .groups(dim)
                .build(&init.sub("dwc")),
            proj: Linear::zeros(&init.sub("proj"), dim, dim),
            heads,
            pool,
        }
    }

    /// `x [B, C, h, w]` → `x + AA(LN(x))`, same shape.
    pub fn forward(&self, tape: &Tape<T>, x: &Var<T>) -> Var<T> {
        let [b, c, h, w] = dims4("AgentAttention", x.shape());
        let (heads, n, agents) = (self.heads, h * w, self.pool * self.pool);
        let d = c / heads;
        let scale: T = lit((d as f64).powf(-0.5));
        // Tokens [B, n, C] ↔ maps [B, C, h, w].
        let to_tokens = |m: &Var<T>| m.reshape(&[b, c, n]).transpose(1, 2);
        let to_map = |t: &Var<T>| t.transpose(1, 2).reshape(&[b, c, h, w]);
        // [B, m, C] → [B, heads, m, d].
        let per_head = |t: &Var<T>, m: usize| t.reshape(&[b, m, heads, d]).permute(&[0, 2, 1, 3]);

        let tokens = to_tokens(&self.norm.forward(tape, x));
        let q = self.q.forward(tape, &tokens);
        let kv = self.kv.forward(tape, &tokens).split(&[c, c], -1);
        let (k, v) = (&kv[0], &kv[1]);
        // Agent tokens: q seen as an image, average-pooled to P × P, flattened row-major.
        let agent = to_map(&q)
            .adaptive_avg_pool2d([self.pool, self.pool])
            .reshape(&[b, c, agents])
            .transpose(1, 2);
        let (qh, kh, vh, ah) = (
            per_head(&q, n),
            per_head(k, n),
            per_head(v, n),
            per_head(&agent, agents),
        );
        // The position biases resized to the map: [heads, P², n] (agent → pixel) and
        // [heads, n, P²] (pixel → agent), broadcast over the batch.
        let resized = |p: &Param<T>| {
            tape.param(p)
                .interpolate_bilinear(h, w, false)
                .reshape(&[heads, agents, n])
        };
        let bias1 = resized(&self.an_bias);
        let bias2 = resized(&self.na_bias).transpose(1, 2);

        let agent_attn = ah
            .mul_scalar(scale)
            .matmul(&kh.transpose(-2, -1))
            .add(&bias1)
            .softmax(-1);
        let agent_v = agent_attn.matmul(&vh);
        let query_attn = qh
            .mul_scalar(scale)
            .matmul(&ah.transpose(-2, -1))
            .add(&bias2)
            .softmax(-1);
        let out = query_attn
            .matmul(&agent_v)
            .permute(&[0, 2, 1, 3])
            .reshape(&[b, n, c]);
        let out = out.add(&to_tokens(&self.dwc.forward(tape, &to_map(v))));
        x.add(&to_map(&self.proj.forward(tape, &out)))
    }
}

impl<T: Float> Module<T> for AgentAttention<T> {
    fn visit<'a>(&'a self, f: &mut dyn FnMut(Entry<'a, T>)) {
        self.norm.visit(f);
        self.q.visit(f);
        self.kv.visit(f);
        self.an_bias.visit(f);
        self.na_bias.visit(f);
        self.dwc.visit(f);
        self.proj.visit(f);
    }
}
