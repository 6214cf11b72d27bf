"""Group-wise correlation volume (spec §7), hourglass aggregation (§8.2) and soft-argmin (§8.3)."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from layers_blocks import BasicConv, FeatureAtt


def gwc_volume(fl, fr, levels: int, groups: int):
    """``C[b, g, d, y, x] = mean_c fl[b, g·cg + c, y, x] · fr[b, g·cg + c, y, x − d]`` for ``x ≥ d``,
    0 for ``x < d`` (a whole plane of zeros when ``d ≥ w``). Shape ``[B, groups, levels, h, w]``."""
    b, c, h, w = fl.shape
    cg = c // groups
    planes = []
    for d in range(levels):
        if d == 0:
            corr = (fl * fr).reshape(b, groups, cg, h, w).mean(2)
        elif d >= w:
            corr = fl.new_zeros(b, groups, h, w)
        else:
            corr = (fl[..., d:] * fr[..., :-d]).reshape(b, groups, cg, h, w - d).mean(2)
            corr = F.pad(corr, (d, 0))
        planes.append(corr)
    return torch.stack(planes, dim=2)


def conv3d(cin, cout, stride=1, k=3, p=1):
    return BasicConv(cin, cout, is_3d=True, kernel_size=k, stride=stride, padding=p)


def deconv3d(cin, cout, bn=True, relu=True):
    return BasicConv(cin, cout, deconv=True, is_3d=True, bn=bn, relu=relu, kernel_size=4, stride=2, padding=1)


class Hourglass(nn.Module):
    """IGEV ``hourglass(in_channels = g)`` with widths 2g, 4g, 6g; ``feats`` = the left feature
    list ``[F4, x8', x16', x32]`` (widths ``cfg.features``). Output: ``C_G [B, g, D, h, w]``."""

    def __init__(self, g: int, feats):
        super().__init__()
        _, f8, f16, f32 = feats
        self.conv1 = nn.Sequential(conv3d(g, 2 * g, 2), conv3d(2 * g, 2 * g))
        self.conv2 = nn.Sequential(conv3d(2 * g, 4 * g, 2), conv3d(4 * g, 4 * g))
        self.conv3 = nn.Sequential(conv3d(4 * g, 6 * g, 2), conv3d(6 * g, 6 * g))
        self.conv3_up = deconv3d(6 * g, 4 * g)
        self.conv2_up = deconv3d(4 * g, 2 * g)
        self.conv1_up = deconv3d(2 * g, g, bn=False, relu=False)
        self.agg_0 = nn.Sequential(conv3d(8 * g, 4 * g, k=1, p=0), conv3d(4 * g, 4 * g), conv3d(4 * g, 4 * g))
        self.agg_1 = nn.Sequential(conv3d(4 * g, 2 * g, k=1, p=0), conv3d(2 * g, 2 * g), conv3d(2 * g, 2 * g))
        self.feature_att_8 = FeatureAtt(2 * g, f8)
        self.feature_att_16 = FeatureAtt(4 * g, f16)
        self.feature_att_32 = FeatureAtt(6 * g, f32)
        self.feature_att_up_16 = FeatureAtt(4 * g, f16)
        self.feature_att_up_8 = FeatureAtt(2 * g, f8)

    def forward(self, x, feats):
        c1 = self.feature_att_8(self.conv1(x), feats[1])
        c2 = self.feature_att_16(self.conv2(c1), feats[2])
        c3 = self.feature_att_32(self.conv3(c2), feats[3])
        c2 = self.agg_0(torch.cat([self.conv3_up(c3), c2], dim=1))
        c2 = self.feature_att_up_16(c2, feats[2])
        c1 = self.agg_1(torch.cat([self.conv2_up(c2), c1], dim=1))
        c1 = self.feature_att_up_8(c1, feats[1])
        return self.conv1_up(c1)


def soft_argmin(logits):
    """Eq. (3): ``Σ_d d · softmax_d(logits)`` for logits ``[B, D, h, w]`` → ``[B, 1, h, w]``."""
    prob = torch.softmax(logits, dim=1)
    d = torch.arange(logits.shape[1], dtype=logits.dtype).reshape(1, -1, 1, 1)
    return (prob * d).sum(1, keepdim=True)
