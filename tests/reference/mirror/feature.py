"""Feature network (spec §5: MobileNetV2 trunk + IN decoder) and the stems / descriptors (§6)."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from layers_blocks import BasicConvIN, Conv2x, MobileNetTrunk


class Feature(MobileNetTrunk):
    """IGEV ``Feature``: the trunk's names (``conv_stem``, ``bn1``, ``block0..4``) at the top level,
    then the decoder ``deconv32_16``, ``deconv16_8``, ``deconv8_4``, ``conv4``.

    Returns ``[x4' (2·c4 @1/4), x8' (2·c8 @1/8), x16' (2·c16 @1/16), x32 (c32 @1/32)]``."""

    def __init__(self, cfg):
        super().__init__(multiplier=cfg.mobilenet_multiplier)
        _, c4, c8, c16, c32 = cfg.trunk
        self.deconv32_16 = Conv2x(c32, c16, True, block=BasicConvIN)
        self.deconv16_8 = Conv2x(2 * c16, c8, True, block=BasicConvIN)
        self.deconv8_4 = Conv2x(2 * c8, c4, True, block=BasicConvIN)
        self.conv4 = BasicConvIN(2 * c4, 2 * c4, kernel_size=3, stride=1, padding=1)

    def forward(self, x):
        _, x4, x8, x16, x32 = super().forward(x)
        x16 = self.deconv32_16(x32, x16)
        x8 = self.deconv16_8(x16, x8)
        x4 = self.conv4(self.deconv8_4(x8, x4))
        return [x4, x8, x16, x32]


class Stem(nn.Sequential):
    """``stem_2`` / ``stem_4`` / ``spx_4``: BasicConv_IN(cin→cout, 3x3, stride s) → Conv(cout→cout,
    3x3, no bias) → InstanceNorm → ReLU (keys ``0.conv.weight``, ``1.weight``)."""

    def __init__(self, cin, cout, stride):
        super().__init__(BasicConvIN(cin, cout, kernel_size=3, stride=stride, padding=1),
                         nn.Conv2d(cout, cout, 3, 1, 1, bias=False))

    def forward(self, x):
        return F.relu(F.instance_norm(super().forward(x), eps=1e-5))
