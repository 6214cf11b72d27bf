"""Torch mirrors of the blocks layer cases, `src/check/layer_cases/blocks.rs`, in the same order.

The modules follow IGEV `core/submodule.py` (BasicConv, BasicConv_IN, Conv2x, Conv2x_IN,
FeatureAtt), RAFT-Stereo `core/extractor.py` (ResidualBlock, BottleneckBlock) and timm's
`mobilenetv2_100` as IGEV's `Feature` slices it (spec §3, §5.1), written here so that their
state_dict names are the originals'.

Run directly, this script also writes `tests/fixtures/layers/mobilenet_trunk_names.json`: the
state_dict names (in order) and shapes of the full-width trunk (without `num_batches_tracked`)
and its parameter count, which `tests/all/layers_blocks.rs` compares with ours:

    .venv/bin/python tests/reference/layers_blocks.py [--check]
"""

from __future__ import annotations

import json
import math
import sys

import torch
import torch.nn.functional as F
from torch import nn

from fixture_lib import any_
from layer_lib import LAYERS_DIR, layer_case

TRUNK_NAMES = LAYERS_DIR / "mobilenet_trunk_names.json"


def leaky(x):
    return F.leaky_relu(x, 0.01)


# --------------------------------------------------------------------------------------------
# IGEV blocks
# --------------------------------------------------------------------------------------------


class BasicConv(nn.Module):
    """conv (bias=False) -> [BatchNorm] -> [LeakyReLU 0.01]; `bn` exists even when unused."""

    def __init__(self, cin, cout, deconv=False, is_3d=False, bn=True, relu=True, **conv_args):
        super().__init__()
        kind = {(False, False): nn.Conv2d, (True, False): nn.ConvTranspose2d,
                (False, True): nn.Conv3d, (True, True): nn.ConvTranspose3d}[(deconv, is_3d)]
        self.conv = kind(cin, cout, bias=False, **conv_args)
        self.bn = (nn.BatchNorm3d if is_3d else nn.BatchNorm2d)(cout)
        self.use_bn, self.relu = bn, relu

    def forward(self, x):
        x = self.conv(x)
        if self.use_bn:
            x = self.bn(x)
        return leaky(x) if self.relu else x


class BasicConvIN(nn.Module):
    """conv (bias=False) -> [InstanceNorm2d, no affine] -> [LeakyReLU 0.01]."""

    def __init__(self, cin, cout, deconv=False, IN=True, relu=True, **conv_args):
        super().__init__()
        self.conv = (nn.ConvTranspose2d if deconv else nn.Conv2d)(cin, cout, bias=False, **conv_args)
        self.use_in, self.relu = IN, relu

    def forward(self, x):
        x = self.conv(x)
        if self.use_in:
            x = F.instance_norm(x, eps=1e-5)
        return leaky(x) if self.relu else x


class Conv2x(nn.Module):
    """conv1 (ConvT 4/2/1 if deconv else Conv 3/2/1) -> nearest-resize to skip -> cat[x, skip]
    -> conv2 (3x3 on 2*out). `block` is BasicConv or BasicConvIN."""

    def __init__(self, cin, cout, deconv, block=BasicConv):
        super().__init__()
        self.conv1 = block(cin, cout, deconv, kernel_size=4 if deconv else 3, stride=2, padding=1)
        self.conv2 = block(2 * cout, 2 * cout, False, kernel_size=3, stride=1, padding=1)

    def forward(self, x, skip):
        x = self.conv1(x)
        if x.shape[-2:] != skip.shape[-2:]:
            x = F.interpolate(x, size=skip.shape[-2:], mode="nearest")
        return self.conv2(torch.cat([x, skip], dim=1))


class FeatureAtt(nn.Module):
    def __init__(self, cv_chan, feat_chan):
        super().__init__()
        self.feat_att = nn.Sequential(
            BasicConv(feat_chan, feat_chan // 2, kernel_size=1, stride=1, padding=0),
            nn.Conv2d(feat_chan // 2, cv_chan, 1))

    def forward(self, cv, feat):
        return torch.sigmoid(self.feat_att(feat)).unsqueeze(2) * cv


# --------------------------------------------------------------------------------------------
# RAFT-Stereo blocks
# --------------------------------------------------------------------------------------------


def make_norm(kind, c):
    return {"batch": lambda: nn.BatchNorm2d(c), "none": lambda: nn.Sequential()}[kind]()


class ResidualBlock(nn.Module):
    """relu(shortcut(x) + relu(n2(conv2(relu(n1(conv1(x))))))); the shortcut's norm is
    registered as `norm3` before `downsample`, so the state_dict lists it under both names."""

    def __init__(self, cin, cout, norm, stride):
        super().__init__()
        self.conv1 = nn.Conv2d(cin, cout, 3, padding=1, stride=stride)
        self.conv2 = nn.Conv2d(cout, cout, 3, padding=1)
        self.norm1 = make_norm(norm, cout)
        self.norm2 = make_norm(norm, cout)
        self.downsample = None
        if stride != 1 or cin != cout:
            self.norm3 = make_norm(norm, cout)
            self.downsample = nn.Sequential(nn.Conv2d(cin, cout, 1, stride=stride), self.norm3)

    def forward(self, x):
        y = F.relu(self.norm1(self.conv1(x)))
        y = F.relu(self.norm2(self.conv2(y)))
        if self.downsample is not None:
            x = self.downsample(x)
        return F.relu(x + y)


class BottleneckBlock(nn.Module):
    """1x1 in->out/4, 3x3 stride s, 1x1 out/4->out, each norm + relu; shortcut norm `norm4`."""

    def __init__(self, cin, cout, norm, stride):
        super().__init__()
        mid = cout // 4
        self.conv1 = nn.Conv2d(cin, mid, 1)
        self.conv2 = nn.Conv2d(mid, mid, 3, padding=1, stride=stride)
        self.conv3 = nn.Conv2d(mid, cout, 1)
        self.norm1 = make_norm(norm, mid)
        self.norm2 = make_norm(norm, mid)
        self.norm3 = make_norm(norm, cout)
        self.downsample = None
        if stride != 1 or cin != cout:
            self.norm4 = make_norm(norm, cout)
            self.downsample = nn.Sequential(nn.Conv2d(cin, cout, 1, stride=stride), self.norm4)

    def forward(self, x):
        y = F.relu(self.norm1(self.conv1(x)))
        y = F.relu(self.norm2(self.conv2(y)))
        y = F.relu(self.norm3(self.conv3(y)))
        if self.downsample is not None:
            x = self.downsample(x)
        return F.relu(x + y)


# --------------------------------------------------------------------------------------------
# MobileNetV2 (timm names)
# --------------------------------------------------------------------------------------------


def make_divisible(v, divisor=8):
    rounded = max(divisor, int(v + divisor / 2) // divisor * divisor)
    return rounded + divisor if rounded < 0.9 * v else rounded


class DepthwiseSeparable(nn.Module):
    def __init__(self, cin, cout, stride):
        super().__init__()
        self.conv_dw = nn.Conv2d(cin, cin, 3, stride=stride, padding=1, groups=cin, bias=False)
        self.bn1 = nn.BatchNorm2d(cin)
        self.conv_pw = nn.Conv2d(cin, cout, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(cout)
        self.has_skip = stride == 1 and cin == cout

    def forward(self, x):
        y = self.bn2(self.conv_pw(F.relu6(self.bn1(self.conv_dw(x)))))
        return y + x if self.has_skip else y


class InvertedResidual(nn.Module):
    def __init__(self, cin, cout, stride, expansion=6.0):
        super().__init__()
        mid = make_divisible(cin * expansion)
        self.conv_pw = nn.Conv2d(cin, mid, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(mid)
        self.conv_dw = nn.Conv2d(mid, mid, 3, stride=stride, padding=1, groups=mid, bias=False)
        self.bn2 = nn.BatchNorm2d(mid)
        self.conv_pwl = nn.Conv2d(mid, cout, 1, bias=False)
        self.bn3 = nn.BatchNorm2d(cout)
        self.has_skip = stride == 1 and cin == cout

    def forward(self, x):
        y = F.relu6(self.bn1(self.conv_pw(x)))
        y = F.relu6(self.bn2(self.conv_dw(y)))
        y = self.bn3(self.conv_pwl(y))
        return y + x if self.has_skip else y


# (depthwise-separable?, repeats, stride, channels) of timm's first six stages, and IGEV's cut.
STAGES = [(True, 1, 1, 16), (False, 2, 2, 24), (False, 3, 2, 32), (False, 4, 2, 64),
          (False, 3, 1, 96), (False, 3, 2, 160)]
GROUPS = [[0], [1], [2], [3, 4], [5]]


class MobileNetTrunk(nn.Module):
    """IGEV `Feature`'s trunk: conv_stem, bn1, act1 (ReLU6), block0..block4, each an
    nn.Sequential of timm stages (each an nn.Sequential of blocks)."""

    def __init__(self, multiplier=1.0, depth_multiplier=1.0):
        super().__init__()
        cin = make_divisible(32 * multiplier)
        self.conv_stem = nn.Conv2d(3, cin, 3, stride=2, padding=1, bias=False)
        self.bn1 = nn.BatchNorm2d(cin)
        for g, stages in enumerate(GROUPS):
            group = []
            for s in stages:
                ds, repeats, stride, c = STAGES[s]
                cout = make_divisible(c * multiplier)
                depth = max(1, math.ceil(repeats * depth_multiplier))
                blocks = []
                for j in range(depth):
                    kind = DepthwiseSeparable if ds else InvertedResidual
                    blocks.append(kind(cin if j == 0 else cout, cout, stride if j == 0 else 1))
                group.append(nn.Sequential(*blocks))
                cin = cout
            setattr(self, f"block{g}", nn.Sequential(*group))

    def forward(self, x):
        x = F.relu6(self.bn1(self.conv_stem(x)))
        outs = []
        for g in range(len(GROUPS)):
            x = getattr(self, f"block{g}")(x)
            outs.append(x)
        return outs


# --------------------------------------------------------------------------------------------
# The full-resolution refinement (ours, src/dmio/refine.rs; after StereoNet's refinement)
# --------------------------------------------------------------------------------------------


class Refinement(nn.Module):
    """stem 3x3 (15 -> C) -> six residual blocks `x + LeakyReLU_0.2(conv3x3_d(x))`, d = 1, 2, 4,
    8, 1, 1 -> head 3x3 (C -> 1): t = tanh(head) slides the disparity towards its higher (t > 0)
    or lower (t < 0) candidate; the disparity enters divided by 32."""

    def __init__(self, channels):
        super().__init__()
        self.stem = nn.Conv2d(15, channels, 3, padding=1)
        self.blocks = nn.ModuleList(
            nn.Conv2d(channels, channels, 3, padding=d, dilation=d) for d in (1, 2, 4, 8, 1, 1))
        self.head = nn.Conv2d(channels, 1, 3, padding=1)

    def forward(self, disp, guide, candidates):
        x = F.leaky_relu(self.stem(torch.cat([disp / 32.0, guide], 1)), 0.2)
        for block in self.blocks:
            x = x + F.leaky_relu(block(x), 0.2)
        t = torch.tanh(self.head(x))
        lo, hi = candidates[:, 0:1], candidates[:, 1:2]
        return disp + t * (hi - lo) * 0.5 + (F.relu(t) + F.relu(-t)) * ((hi + lo) * 0.5 - disp)


def trunk_flat(m, x):
    return torch.cat([o.reshape(-1) for o in m(x)])


def trunk_names() -> bytes:
    """The full-width trunk's state_dict as JSON: `order` (names in state_dict order),
    `parameter_count` (learnable scalars) and `state_dict` (name -> shape, sorted)."""
    m = MobileNetTrunk()
    shapes = {k: list(v.shape) for k, v in m.state_dict().items() if not k.endswith("num_batches_tracked")}
    count = sum(p.numel() for p in m.parameters())
    entries = ",\n".join(f"  {json.dumps(k)}: {json.dumps(shapes[k])}" for k in sorted(shapes))
    order = ",\n".join(f"  {json.dumps(k)}" for k in shapes)
    text = (f'{{\n "order": [\n{order}\n ],\n "parameter_count": {count},\n'
            f' "state_dict": {{\n{entries}\n }}\n}}\n')
    assert json.loads(text) == {"order": list(shapes), "parameter_count": count, "state_dict": shapes}
    return text.encode("utf-8")


def write_trunk_names(check: bool = False) -> bool:
    """Writes (or, with `check`, compares) TRUNK_NAMES; returns True if it was up to date."""
    blob = trunk_names()
    same = TRUNK_NAMES.exists() and TRUNK_NAMES.read_bytes() == blob
    if not same and not check:
        TRUNK_NAMES.write_bytes(blob)
    print(f"{TRUNK_NAMES.name:<28} {len(blob):>8} B  {'ok' if same else ('STALE' if check else 'written')}")
    return same


# --------------------------------------------------------------------------------------------
# Cases (same order as blocks.rs)
# --------------------------------------------------------------------------------------------

CASES = [
    layer_case("basic_conv2d_bn_train", [any_(2, 3, 5, 5)],
               lambda: BasicConv(3, 4, kernel_size=3, padding=1)),
    layer_case("basic_conv3d_bn_eval", [any_(1, 2, 4, 5, 5)],
               lambda: BasicConv(2, 3, is_3d=True, kernel_size=3, stride=2, padding=1), train=False),
    layer_case("basic_conv3d_deconv_train", [any_(2, 3, 2, 3, 3)],
               lambda: BasicConv(3, 2, deconv=True, is_3d=True, kernel_size=4, stride=2, padding=1)),
    layer_case("basic_conv3d_deconv_no_bn", [any_(1, 3, 2, 3, 3)],
               lambda: BasicConv(3, 2, deconv=True, is_3d=True, bn=False, relu=False,
                                 kernel_size=4, stride=2, padding=1)),
    layer_case("basic_conv_in", [any_(2, 3, 6, 6)],
               lambda: BasicConvIN(3, 4, kernel_size=3, stride=2, padding=1)),
    layer_case("conv2x_deconv", [any_(2, 4, 3, 3), any_(2, 3, 6, 6)], lambda: Conv2x(4, 3, True)),
    layer_case("conv2x_in_resize", [any_(1, 3, 6, 6), any_(1, 2, 4, 4)],
               lambda: Conv2x(3, 2, False, block=BasicConvIN)),
    layer_case("residual_block_identity", [any_(2, 4, 5, 5)], lambda: ResidualBlock(4, 4, "batch", 1),
               train=False),
    layer_case("residual_block_downsample", [any_(2, 3, 6, 6)], lambda: ResidualBlock(3, 4, "batch", 2),
               train=False),
    layer_case("residual_block_no_norm", [any_(1, 3, 6, 6)], lambda: ResidualBlock(3, 4, "none", 2)),
    layer_case("bottleneck_block_downsample", [any_(2, 4, 6, 6)], lambda: BottleneckBlock(4, 8, "batch", 2),
               train=False),
    layer_case("bottleneck_block_identity", [any_(1, 8, 4, 4)], lambda: BottleneckBlock(8, 8, "batch", 1),
               train=False),
    layer_case("feature_att", [any_(2, 3, 2, 3, 4), any_(2, 4, 3, 4)], lambda: FeatureAtt(3, 4), train=False),
    layer_case("mobilenet_ds_block", [any_(2, 4, 5, 5)], lambda: DepthwiseSeparable(4, 3, 1)),
    layer_case("mobilenet_ir_block_residual", [any_(2, 3, 4, 4)], lambda: InvertedResidual(3, 3, 1)),
    layer_case("mobilenet_ir_block_stride2", [any_(2, 3, 6, 6)], lambda: InvertedResidual(3, 4, 2)),
    layer_case("disparity_refinement", [any_(2, 1, 10, 10), any_(2, 14, 10, 10), any_(2, 2, 10, 10)],
               lambda: Refinement(4)),
    # `trunk_case()` in blocks.rs (not in its `cases()`, see there), compared by layers_blocks.rs.
    layer_case("mobilenet_trunk", [any_(1, 3, 32, 32)],
               lambda: MobileNetTrunk(multiplier=0.05, depth_multiplier=0.1), trunk_flat, train=False),
]


if __name__ == "__main__":
    from fixture_lib import configure_torch

    configure_torch()
    up_to_date = write_trunk_names(check="--check" in sys.argv[1:])
    sys.exit(0 if up_to_date or "--check" not in sys.argv[1:] else 1)
