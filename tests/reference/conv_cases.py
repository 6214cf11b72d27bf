"""Torch mirrors of the conv op cases, `src/check/cases/conv.rs`, in the same order."""

from __future__ import annotations

import torch.nn.functional as F

from fixture_lib import Case, any_, case

CASES: list[Case] = [
    case(
        "conv2d_3x3_pad1_bias",
        [any_(2, 3, 5, 6), any_(4, 3, 3, 3), any_(4)],
        lambda x, w, b: F.conv2d(x, w, b, padding=1),
    ),
    case(
        "conv2d_stride2",
        [any_(1, 3, 7, 6), any_(4, 3, 3, 3)],
        lambda x, w: F.conv2d(x, w, None, stride=2, padding=1),
    ),
    case(
        "conv2d_dilation2",
        [any_(1, 2, 7, 8), any_(3, 2, 3, 3), any_(3)],
        lambda x, w, b: F.conv2d(x, w, b, padding=1, dilation=2),
    ),
    case(
        "conv2d_groups2",
        [any_(2, 4, 5, 6), any_(4, 2, 3, 2), any_(4)],
        lambda x, w, b: F.conv2d(x, w, b, padding=1, groups=2),
    ),
    case(
        "conv2d_depthwise",
        [any_(1, 4, 6, 5), any_(4, 1, 3, 3), any_(4)],
        lambda x, w, b: F.conv2d(x, w, b, padding=1, groups=4),
    ),
    case(
        "conv2d_1x1",
        [any_(2, 3, 5, 6), any_(4, 3, 1, 1), any_(4)],
        lambda x, w, b: F.conv2d(x, w, b),
    ),
    case(
        "conv3d_3x3x3_pad1",
        [any_(1, 2, 4, 5, 6), any_(3, 2, 3, 3, 3), any_(3)],
        lambda x, w, b: F.conv3d(x, w, b, padding=1),
    ),
    case(
        "conv3d_stride2",
        [any_(1, 2, 5, 5, 6), any_(2, 2, 3, 3, 3)],
        lambda x, w: F.conv3d(x, w, None, stride=2, padding=1),
    ),
    case(
        "conv_transpose2d_4x4_s2_p1",
        [any_(2, 3, 3, 4), any_(3, 2, 4, 4), any_(2)],
        lambda x, w, b: F.conv_transpose2d(x, w, b, stride=2, padding=1),
    ),
    case(
        "conv_transpose2d_output_padding",
        [any_(1, 2, 3, 4), any_(2, 3, 3, 3), any_(3)],
        lambda x, w, b: F.conv_transpose2d(x, w, b, stride=2, padding=1, output_padding=1),
    ),
    case(
        "conv_transpose3d_4x4x4_s2_p1",
        [any_(1, 2, 2, 3, 3), any_(2, 2, 4, 4, 4), any_(2)],
        lambda x, w, b: F.conv_transpose3d(x, w, b, stride=2, padding=1),
    ),
    # 64 channels in and out: the Winograd path of the Rust side, with partial 2x2 tiles.
    case(
        "conv2d_3x3_winograd",
        [any_(1, 64, 3, 5), any_(64, 64, 3, 3), any_(64)],
        lambda x, w, b: F.conv2d(x, w, b, padding=1),
    ),
]
