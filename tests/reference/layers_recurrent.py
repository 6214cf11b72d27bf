"""Torch mirrors of the recurrent layer cases, `src/check/layer_cases/recurrent.rs`, in the same order.

ConvGRU as IGEV's (spec §12.4), the T-GRU (spec §12.6: the same t_e added to all three
pre-activations) and the DMIO time encoder (spec §13). GRU case inputs follow IGEV's argument
order: h, cz, cr, cq, x..., then t_e. The time encoder's t is data, fixed to TIMES in the cases.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from fixture_lib import any_
from layer_lib import layer_case

TIMES = (0.3, 0.85)
B, H, W = 2, 3, 4


class ConvGRU(nn.Module):
    """h' = (1 - z) h + z q over x = cat(inputs); with t_e [B, hidden] it is the T-GRU."""

    def __init__(self, hidden: int, inputs: int):
        super().__init__()
        self.convz = nn.Conv2d(hidden + inputs, hidden, 3, padding=1)
        self.convr = nn.Conv2d(hidden + inputs, hidden, 3, padding=1)
        self.convq = nn.Conv2d(hidden + inputs, hidden, 3, padding=1)

    def forward(self, h, cz, cr, cq, xs, t_e=None):
        x = torch.cat(list(xs), dim=1)

        def pre(conv, inp, bias):
            a = conv(inp) + bias
            return a if t_e is None else a + t_e[:, :, None, None]

        hx = torch.cat([h, x], dim=1)
        z = torch.sigmoid(pre(self.convz, hx, cz))
        r = torch.sigmoid(pre(self.convr, hx, cr))
        q = torch.tanh(pre(self.convq, torch.cat([r * h, x], dim=1), cq))
        return (1 - z) * h + z * q


def sinusoid(t, dim: int) -> torch.Tensor:
    """[sin(s w_k)..., cos(s w_k)...] of s = 1000 t, w_k = exp(-ln(10000) k / (dim/2 - 1)), in float64."""
    half = dim // 2
    k = torch.arange(half, dtype=torch.float64)
    w = torch.exp(-math.log(10000.0) * k / (half - 1))
    s = 1000.0 * torch.tensor(t, dtype=torch.float64)[:, None]
    return torch.cat([torch.sin(s * w), torch.cos(s * w)], dim=1)


class TimeEncoder(nn.Module):
    """t_e = mlp(e(t)), mlp = Linear(dim, hidden), GELU (erf), Linear(hidden, dim).

    The sinusoid is computed in float64 and rounded once to the module's dtype (as ours)."""

    def __init__(self, dim: int, hidden: int):
        super().__init__()
        self.dim = dim
        self.mlp = nn.Sequential(nn.Linear(dim, hidden), nn.GELU(), nn.Linear(hidden, dim))
        nn.init.zeros_(self.mlp[2].weight)
        nn.init.zeros_(self.mlp[2].bias)

    def forward(self, t):
        e = sinusoid(t, self.dim).to(self.mlp[0].weight.dtype)
        return self.mlp(e)


class TimeConditionedGRU(nn.Module):
    def __init__(self, hidden: int, inputs: int, mlp_hidden: int):
        super().__init__()
        self.time_encoder = TimeEncoder(hidden, mlp_hidden)
        self.gru04 = ConvGRU(hidden, inputs)

    def forward(self, h, cz, cr, cq, x):
        return self.gru04(h, cz, cr, cq, [x], self.time_encoder(TIMES))


def gru_inputs(hidden: int, *widths: int):
    return [any_(B, hidden, H, W) for _ in range(4)] + [any_(B, c, H, W) for c in widths]


CASES = [
    layer_case("conv_gru_one_input", gru_inputs(5, 3), lambda: ConvGRU(5, 3),
               lambda m, h, cz, cr, cq, x: m(h, cz, cr, cq, [x])),
    layer_case("conv_gru_two_inputs", gru_inputs(4, 3, 2), lambda: ConvGRU(4, 5),
               lambda m, h, cz, cr, cq, x0, x1: m(h, cz, cr, cq, [x0, x1])),
    layer_case("t_gru", gru_inputs(5, 4) + [any_(B, 5)], lambda: ConvGRU(5, 4),
               lambda m, h, cz, cr, cq, x, t_e: m(h, cz, cr, cq, [x], t_e)),
    layer_case("time_encoder", [], lambda: TimeEncoder(8, 16), lambda m: m(TIMES)),
    layer_case("time_encoder_t_gru", gru_inputs(6, 4), lambda: TimeConditionedGRU(6, 4, 16)),
]
