"""Torch mirrors of the attention layer cases, `src/check/layer_cases/attention.rs`, in the same order.

Our own torch code following spec §10.2 (Restormer MDTA with pre-LayerNorm and residual, the gated
feed-forward network, the context-branch module `context_att.l`) and §12.3 (agent attention as a
pre-norm residual block on an NCHW map). State_dict keys equal the Rust modules' names (§20.6).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from fixture_lib import any_
from layer_lib import layer_case
from layers_basic import RestormerLayerNorm


def smish(x: torch.Tensor) -> torch.Tensor:
    """Eq. (6): x * tanh(ln(1 + sigmoid(x)))."""
    return x * torch.tanh(torch.log1p(torch.sigmoid(x)))


class MDTA(nn.Module):
    """Restormer's multi-Dconv head transposed attention (no residual, no norm): keys
    `temperature`, `qkv`, `qkv_dwconv`, `project_out`."""

    def __init__(self, dim: int, heads: int):
        super().__init__()
        self.heads = heads
        self.temperature = nn.Parameter(torch.ones(heads, 1, 1))
        self.qkv = nn.Conv2d(dim, 3 * dim, 1, bias=False)
        self.qkv_dwconv = nn.Conv2d(3 * dim, 3 * dim, 3, padding=1, groups=3 * dim, bias=False)
        self.project_out = nn.Conv2d(dim, dim, 1, bias=False)

    def forward(self, x):
        b, c, h, w = x.shape
        q, k, v = self.qkv_dwconv(self.qkv(x)).chunk(3, dim=1)
        q, k, v = (t.reshape(b, self.heads, c // self.heads, h * w) for t in (q, k, v))
        q = F.normalize(q, dim=-1)
        k = F.normalize(k, dim=-1)
        attn = torch.softmax((q @ k.transpose(-2, -1)) * self.temperature, dim=-1)
        return self.project_out((attn @ v).reshape(b, c, h, w))


class GatedFeedForward(nn.Module):
    """Restormer's `FeedForward` (bias=False): keys `project_in`, `dwconv`, `project_out`."""

    def __init__(self, dim: int, gate: str):
        super().__init__()
        hidden = int(dim * 2.66)
        self.gate = {"smish": smish, "gelu": F.gelu}[gate]
        self.project_in = nn.Conv2d(dim, 2 * hidden, 1, bias=False)
        self.dwconv = nn.Conv2d(2 * hidden, 2 * hidden, 3, padding=1, groups=2 * hidden, bias=False)
        self.project_out = nn.Conv2d(hidden, dim, 1, bias=False)

    def forward(self, x):
        u1, u2 = self.dwconv(self.project_in(x)).chunk(2, dim=1)
        return self.project_out(self.gate(u1) * u2)


class ContextBlock(nn.Module):
    """The transformer block of `context_att.l`: optional `norm1`/`attn` (x + attn(norm1(x))),
    optional `norm2`/`ffn` (x + ffn(norm2(x))), optional SMISH at the end."""

    def __init__(self, dim: int, heads: int, attn: bool = True, ffn_gate: str | None = None,
                 out_smish: bool = False):
        super().__init__()
        if attn:
            self.norm1 = RestormerLayerNorm(dim)
            self.attn = MDTA(dim, heads)
        if ffn_gate is not None:
            self.norm2 = RestormerLayerNorm(dim)
            self.ffn = GatedFeedForward(dim, ffn_gate)
        self.has_attn, self.has_ffn, self.out_smish = attn, ffn_gate is not None, out_smish

    def forward(self, x):
        if self.has_attn:
            x = x + self.attn(self.norm1(x))
        if self.has_ffn:
            x = x + self.ffn(self.norm2(x))
        return smish(x) if self.out_smish else x


class AgentAttentionBlock(nn.Module):
    """Spec §12.3: x + AA(LN(x)) on [B, C, h, w], pixels as row-major tokens, P×P agents pooled
    from q, resized position biases, depthwise-conv term on v, output projection."""

    def __init__(self, dim: int, heads: int, pool: int):
        super().__init__()
        self.heads, self.pool = heads, pool
        self.norm = nn.LayerNorm(dim)
        self.q = nn.Linear(dim, dim)
        self.kv = nn.Linear(dim, 2 * dim)
        self.an_bias = nn.Parameter(torch.randn(heads, pool * pool, pool, pool) * 0.02)
        self.na_bias = nn.Parameter(torch.randn(heads, pool * pool, pool, pool) * 0.02)
        self.dwc = nn.Conv2d(dim, dim, 3, padding=1, groups=dim)
        self.proj = nn.Linear(dim, dim)

    def forward(self, x):
        b, c, h, w = x.shape
        n, a, nh = h * w, self.pool * self.pool, self.heads
        d = c // nh
        scale = d ** -0.5
        t = self.norm(x.flatten(2).transpose(1, 2))  # [B, n, C]
        q = self.q(t)
        k, v = self.kv(t).chunk(2, dim=-1)
        agents = F.adaptive_avg_pool2d(q.transpose(1, 2).reshape(b, c, h, w), self.pool)
        agents = agents.reshape(b, c, a).transpose(1, 2)  # [B, P², C]

        def heads_of(z):
            return z.reshape(b, z.shape[1], nh, d).transpose(1, 2)

        qh, kh, vh, ah = heads_of(q), heads_of(k), heads_of(v), heads_of(agents)
        an = F.interpolate(self.an_bias, size=(h, w), mode="bilinear", align_corners=False).reshape(nh, a, n)
        na = F.interpolate(self.na_bias, size=(h, w), mode="bilinear", align_corners=False).reshape(nh, a, n)
        agent_v = torch.softmax((ah * scale) @ kh.transpose(-2, -1) + an, dim=-1) @ vh  # [B, h, P², d]
        attn = torch.softmax((qh * scale) @ ah.transpose(-2, -1) + na.transpose(1, 2), dim=-1)
        out = (attn @ agent_v).transpose(1, 2).reshape(b, n, c)
        out = out + self.dwc(v.transpose(1, 2).reshape(b, c, h, w)).flatten(2).transpose(1, 2)
        return x + self.proj(out).transpose(1, 2).reshape(b, c, h, w)


CASES = [
    layer_case("channel_attention", [any_(2, 8, 3, 4)], lambda: ContextBlock(8, 2)),
    layer_case("gdfn_smish", [any_(1, 8, 3, 4)], lambda: ContextBlock(8, 2, attn=False, ffn_gate="smish")),
    layer_case("gdfn_gelu", [any_(1, 8, 3, 4)], lambda: ContextBlock(8, 2, attn=False, ffn_gate="gelu")),
    layer_case("context_attention", [any_(1, 8, 4, 5)], lambda: ContextBlock(8, 2, out_smish=True)),
    layer_case("context_attention_ffn", [any_(1, 8, 3, 4)],
               lambda: ContextBlock(8, 2, ffn_gate="smish", out_smish=True)),
    layer_case("agent_attention_p2", [any_(2, 8, 3, 4)], lambda: AgentAttentionBlock(8, 2, 2)),
    layer_case("agent_attention_p3", [any_(1, 8, 4, 5)], lambda: AgentAttentionBlock(8, 2, 3)),
]
