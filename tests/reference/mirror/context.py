"""Context network (spec §10.1: IGEV/RAFT-Stereo ``MultiBasicEncoder``, BatchNorm, n_downsample 2)
and the DMIO context attention (§10.2, ``context_att.l``)."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from layers_attention import ContextBlock
from layers_blocks import ResidualBlock


def _layer(cin, cout, stride):
    return nn.Sequential(ResidualBlock(cin, cout, "batch", stride), ResidualBlock(cout, cout, "batch", 1))


class MultiBasicEncoder(nn.Module):
    """``cnet``: conv1 (7x7, stride 1) + norm1 + ReLU, layer1 (c0, s1), layer2 (c1, s2), layer3 (c2, s2),
    layer4 / layer5 (c2, s2), output heads per level (index 0: hidden, 1: context).

    Returns ``[(hid04, ctx04), (hid08, ctx08), (hid16, ctx16)]`` (raw, before tanh / ReLU)."""

    def __init__(self, widths, hidden):
        super().__init__()
        c0, c1, c2 = widths
        self.conv1 = nn.Conv2d(3, c0, 7, stride=1, padding=3)
        self.norm1 = nn.BatchNorm2d(c0)
        self.layer1 = _layer(c0, c0, 1)
        self.layer2 = _layer(c0, c1, 2)
        self.layer3 = _layer(c1, c2, 2)
        self.layer4 = _layer(c2, c2, 2)
        self.layer5 = _layer(c2, c2, 2)

        def head():
            return nn.Sequential(ResidualBlock(c2, c2, "batch", 1), nn.Conv2d(c2, hidden, 3, padding=1))

        self.outputs04 = nn.ModuleList([head(), head()])
        self.outputs08 = nn.ModuleList([head(), head()])
        self.outputs16 = nn.ModuleList([nn.Conv2d(c2, hidden, 3, padding=1) for _ in range(2)])

    def forward(self, x):
        x = F.relu(self.norm1(self.conv1(x)))
        x = self.layer3(self.layer2(self.layer1(x)))
        y = self.layer4(x)
        z = self.layer5(y)
        return [tuple(f(x) for f in self.outputs04), tuple(f(y) for f in self.outputs08),
                tuple(f(z) for f in self.outputs16)]


def context_attention(cfg):
    """``context_att`` (one ContextBlock per level), or None when neither CA nor SMISH is on.

    CA on: ``smish?(x + MDTA(LN(x)))`` (+ GDFN with SMISH gate when ``ffn``); CA off and SMISH on:
    ``smish(x)`` (a parameter-free block)."""
    if not (cfg.channel_attention or cfg.smish):
        return None
    return nn.ModuleList([
        ContextBlock(cfg.hidden, cfg.heads, attn=cfg.channel_attention,
                     ffn_gate="smish" if cfg.ffn else None, out_smish=cfg.smish)
        for _ in range(3)])
