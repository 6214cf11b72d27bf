"""Torch mirrors of the sampling op cases, `src/check/cases/sampling.rs`, in the same order.

Ops with kinks at integers take an `Any` input x and use `base + 0.5 + 0.4·tanh(x)` with a fixed
integer base per element (`fractional`, as in the Rust file), so that the fractional part stays in
(0.114, 0.886).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from fixture_lib import Case, any_, case

# --------------------------------------------------------------------------------------------
# Helpers mirroring sampling.rs.
# --------------------------------------------------------------------------------------------


def bases(shape: tuple[int, ...], step: int, modulus: int, offset: int) -> list[float]:
    """Integer bases `(i·step mod modulus) + offset` of the elements of `shape`, row-major."""
    n = 1
    for d in shape:
        n *= d
    return [float(i * step % modulus + offset) for i in range(n)]


def fractional(x: torch.Tensor, base: list[float]) -> torch.Tensor:
    """((tanh(x)·0.4) + 0.5) + base, in the order of the Rust `fractional`."""
    b = torch.tensor(base, dtype=x.dtype).reshape(x.shape)
    return torch.tanh(x) * 0.4 + 0.5 + b


def linear_sample_1d(volume: torch.Tensor, p: torch.Tensor) -> torch.Tensor:
    """dmio `linear_sample_1d`: volume [M, C, L] (or [M, L]) sampled at p [M, K] in element units,
    as `F.grid_sample` (bilinear, zeros, align_corners=True) on a height-1 image [M, C, 1, L]
    with grid x = 2p/(L-1) - 1, y = 0 (IGEV `bilinear_sampler`)."""
    flat = volume.dim() == 2
    if flat:
        volume = volume.unsqueeze(1)
    length = volume.shape[-1]
    gx = 2 * p / (length - 1) - 1
    grid = torch.stack([gx, torch.zeros_like(gx)], dim=-1).unsqueeze(1)  # [M, 1, K, 2]
    out = F.grid_sample(volume.unsqueeze(2), grid, mode="bilinear", padding_mode="zeros", align_corners=True)
    out = out.squeeze(2)  # [M, C, K]
    return out.squeeze(1) if flat else out


def unfold3x3(x: torch.Tensor) -> torch.Tensor:
    b, c, h, w = x.shape
    return F.unfold(x, 3, padding=1).reshape(b, c * 9, h, w)


def groupwise_correlation(fea1: torch.Tensor, fea2: torch.Tensor, num_groups: int) -> torch.Tensor:
    """IGEV `core/submodule.py` `groupwise_correlation`, verbatim."""
    B, C, H, W = fea1.shape
    assert C % num_groups == 0
    channels_per_group = C // num_groups
    cost = (fea1 * fea2).view([B, num_groups, channels_per_group, H, W]).mean(dim=2)
    assert cost.shape == (B, num_groups, H, W)
    return cost


def build_gwc_volume(refimg_fea: torch.Tensor, targetimg_fea: torch.Tensor, maxdisp: int, num_groups: int) -> torch.Tensor:
    """IGEV `core/submodule.py` `build_gwc_volume`, verbatim (paper Eq. 1, spec §7)."""
    B, C, H, W = refimg_fea.shape
    volume = refimg_fea.new_zeros([B, num_groups, maxdisp, H, W])
    for i in range(maxdisp):
        if i > 0:
            volume[:, :, i, :, i:] = groupwise_correlation(refimg_fea[:, :, :, i:], targetimg_fea[:, :, :, :-i], num_groups)
        else:
            volume[:, :, i, :, :] = groupwise_correlation(refimg_fea, targetimg_fea, num_groups)
    volume = volume.contiguous()
    return volume


def all_pairs_correlation(fmap1: torch.Tensor, fmap2: torch.Tensor) -> torch.Tensor:
    """IGEV `CorrBlock1D.corr` (paper Eq. 4, spec §11.1) without its singleton axis: [B, H, W1, W2]."""
    B, D, H, W1 = fmap1.shape
    W2 = fmap2.shape[-1]
    corr = torch.einsum("aijk,aijh->ajkh", fmap1, fmap2)
    return corr.reshape(B, H, W1, W2).contiguous()


LANE_BASES = bases((3, 5), 5, 9, -2)
FLAT_BASES = bases((4, 3), 4, 11, -2)
RELU6_BASES = bases((4, 6), 7, 12, -3)

# --------------------------------------------------------------------------------------------
# The cases, in the order of `cases` in src/check/cases/sampling.rs.
# --------------------------------------------------------------------------------------------

CASES: list[Case] = [
    case("bilinear_align_up", [any_(1, 2, 3, 4)],
         lambda x: F.interpolate(x, size=(5, 7), mode="bilinear", align_corners=True)),
    case("bilinear_align_down", [any_(1, 2, 7, 9)],
         lambda x: F.interpolate(x, size=(4, 5), mode="bilinear", align_corners=True)),
    case("bilinear_up", [any_(1, 2, 3, 4)],
         lambda x: F.interpolate(x, size=(7, 6), mode="bilinear", align_corners=False)),
    case("bilinear_down", [any_(2, 1, 8, 9)],
         lambda x: F.interpolate(x, size=(3, 4), mode="bilinear", align_corners=False)),
    case("bilinear_x2", [any_(1, 2, 3, 4)],
         lambda x: F.interpolate(x, scale_factor=2, mode="bilinear", align_corners=False)),
    case("nearest_x2", [any_(1, 2, 3, 4)], lambda x: F.interpolate(x, scale_factor=2, mode="nearest")),
    case("nearest_resize", [any_(1, 2, 5, 4)], lambda x: F.interpolate(x, size=(3, 7), mode="nearest")),
    case("linear_sample_1d", [any_(3, 2, 6), any_(3, 5)],
         lambda v, x: linear_sample_1d(v, fractional(x, LANE_BASES))),
    case("linear_sample_1d_flat", [any_(4, 7), any_(4, 3)],
         lambda v, x: linear_sample_1d(v, fractional(x, FLAT_BASES))),
    case("unfold3x3", [any_(2, 2, 3, 4)], unfold3x3),
    case("relu6", [any_(4, 6)], lambda x: F.relu6(fractional(x, RELU6_BASES))),
    case("softmax_disparity", [any_(1, 2, 5, 3, 4)], lambda x: torch.softmax(x, dim=2)),
    case("softmax_strided", [any_(1, 2, 5, 3, 4)], lambda x: torch.softmax(x, dim=2)),
    case("gwc_volume", [any_(2, 8, 3, 7), any_(2, 8, 3, 7)], lambda l, r: build_gwc_volume(l, r, 5, 4)),
    case("all_pairs_correlation", [any_(2, 6, 3, 5), any_(2, 6, 3, 4)], all_pairs_correlation),
]
