"""Torch mirrors of the basic layer cases, `src/check/layer_cases/basic.rs`, in the same order."""

from __future__ import annotations

import torch
from torch import nn

from fixture_lib import any_
from layer_lib import layer_case

EPS = 1e-5


class WithBiasLayerNorm(nn.Module):
    """Restormer's `WithBias_LayerNorm` over the last axis (biased variance, eps 1e-5)."""

    def __init__(self, c: int):
        super().__init__()
        self.weight = nn.Parameter(torch.ones(c))
        self.bias = nn.Parameter(torch.zeros(c))

    def forward(self, x):
        mu = x.mean(-1, keepdim=True)
        sigma = x.var(-1, keepdim=True, unbiased=False)
        return (x - mu) / torch.sqrt(sigma + EPS) * self.weight + self.bias


class BiasFreeLayerNorm(nn.Module):
    """Restormer's `BiasFree_LayerNorm`: scaled by 1/std, not centred."""

    def __init__(self, c: int):
        super().__init__()
        self.weight = nn.Parameter(torch.ones(c))

    def forward(self, x):
        sigma = x.var(-1, keepdim=True, unbiased=False)
        return x / torch.sqrt(sigma + EPS) * self.weight


class RestormerLayerNorm(nn.Module):
    """Restormer's `LayerNorm(dim, type)`: NCHW → (B, HW, C), normalise over C, back."""

    def __init__(self, c: int, bias: bool = True):
        super().__init__()
        self.body = WithBiasLayerNorm(c) if bias else BiasFreeLayerNorm(c)

    def forward(self, x):
        b, c, h, w = x.shape
        tokens = x.reshape(b, c, h * w).transpose(1, 2)
        return self.body(tokens).transpose(1, 2).reshape(b, c, h, w)


CASES = [
    layer_case("conv2d_s2_bias", [any_(2, 3, 7, 6)], lambda: nn.Conv2d(3, 4, 3, stride=2, padding=1)),
    layer_case("conv2d_depthwise", [any_(1, 4, 5, 5)], lambda: nn.Conv2d(4, 4, 3, padding=1, groups=4, bias=False)),
    layer_case("conv3d_p1", [any_(1, 2, 3, 4, 5)], lambda: nn.Conv3d(2, 3, 3, padding=1)),
    layer_case("conv_transpose2d_k4s2", [any_(1, 3, 3, 4)], lambda: nn.ConvTranspose2d(3, 2, 4, stride=2, padding=1)),
    layer_case("conv_transpose3d_k4s2", [any_(1, 2, 2, 3, 3)],
               lambda: nn.ConvTranspose3d(2, 2, 4, stride=2, padding=1, bias=False)),
    layer_case("linear", [any_(2, 4, 5)], lambda: nn.Linear(5, 3)),
    layer_case("batch_norm2d_train_module", [any_(2, 3, 4, 5)], lambda: nn.BatchNorm2d(3)),
    layer_case("batch_norm3d_eval_module", [any_(2, 3, 2, 3, 4)], lambda: nn.BatchNorm3d(3), train=False),
    layer_case("restormer_layer_norm", [any_(2, 4, 3, 3)], lambda: RestormerLayerNorm(4)),
    layer_case("restormer_layer_norm_bias_free", [any_(2, 4, 3, 3)], lambda: RestormerLayerNorm(4, bias=False)),
]
