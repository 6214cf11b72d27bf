"""Torch mirrors of the masked-loss cases, `src/check/cases/loss.rs`, in the same order.

The losses are written with torch's own functions where torch has them (`F.smooth_l1_loss`,
`F.l1_loss` on the valid pixels, mean reduction) and, for SSIM, from the formula with
`F.conv2d` per moment. The ground truth
and the mask are the fixed patterns of the Rust file (data, not inputs).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

from fixture_lib import any_, case, wide


def loss_mask(shape) -> torch.Tensor:
    """`loss_mask` of the Rust file: flat index i is valid unless (7 i + 3) mod 5 == 0."""
    n = math.prod(shape)
    idx = torch.arange(n)
    return ((7 * idx + 3) % 5 != 0).reshape(shape)


def loss_target(shape, dtype) -> torch.Tensor:
    """`loss_target` of the Rust file: ((37 i) mod 101)/25 - 2 at flat index i."""
    idx = torch.arange(math.prod(shape), dtype=torch.float64)
    return (((37 * idx) % 101) / 25.0 - 2.0).reshape(shape).to(dtype)


def smooth_l1_masked(pred):
    m = loss_mask(pred.shape)
    gt = loss_target(pred.shape, pred.dtype)
    return F.smooth_l1_loss(pred[m], gt[m], beta=1.0, reduction="mean")


def l1_masked(pred):
    m = loss_mask(pred.shape)
    gt = loss_target(pred.shape, pred.dtype)
    return F.l1_loss(pred[m], gt[m], reduction="mean")


def gaussian_window(dtype) -> torch.Tensor:
    """11x11 Gaussian, sigma 1.5, normalised to sum 1, as [1, 1, 11, 11]."""
    coords = torch.arange(11, dtype=torch.float64) - 5.0
    g = torch.exp(-(coords ** 2) / (2 * 1.5 ** 2))
    g = g / g.sum()
    return torch.outer(g, g).to(dtype)[None, None]


def ssim_masked(pred, data_range=4.0):
    m = loss_mask(pred.shape)
    gt = loss_target(pred.shape, pred.dtype)
    # As the Rust case: the prediction at invalid pixels is held at 0.5 * target.
    pred = torch.where(m, pred, 0.5 * gt)
    p = pred / data_range
    g = torch.where(m, gt / data_range, p.detach())
    w = gaussian_window(pred.dtype)

    def blur(x):
        return F.conv2d(x, w, padding=5)

    mu_p, mu_g = blur(p), blur(g)
    var_p = blur(p * p) - mu_p ** 2
    var_g = blur(g * g) - mu_g ** 2
    cov = blur(p * g) - mu_p * mu_g
    c1, c2 = 0.01 ** 2, 0.03 ** 2
    ssim = ((2 * mu_p * mu_g + c1) * (2 * cov + c2)) / ((mu_p ** 2 + mu_g ** 2 + c1) * (var_p + var_g + c2))
    return 1.0 - ssim[m].mean()


def allowed_classes(shape) -> torch.Tensor:
    """`allowed_classes` of the Rust file: flat index i is allowed unless (3 i + 1) mod 4 == 0."""
    idx = torch.arange(math.prod(shape))
    return ((3 * idx + 1) % 4 != 0).reshape(shape)


def class_targets(shape, dtype) -> torch.Tensor:
    """`class_targets` of the Rust file: ((5 i) mod 7 + 1)/8 at flat index i."""
    idx = torch.arange(math.prod(shape), dtype=torch.float64)
    return (((5 * idx) % 7 + 1) / 8.0).reshape(shape).to(dtype)


def soft_cross_entropy_masked(logits):
    """Row by row: torch's log_softmax over the allowed classes only, weighted by the targets,
    then the mean over the valid rows."""
    allowed = allowed_classes(logits.shape)
    target = class_targets(logits.shape, logits.dtype)
    valid = loss_mask(logits.shape[:1])
    losses = []
    for m in range(logits.shape[0]):
        if valid[m]:
            keep = allowed[m]
            log_p = torch.log_softmax(logits[m][keep], dim=0)
            losses.append(-(target[m][keep] * log_p).sum())
    return torch.stack(losses).mean()


CASES = [
    case("smooth_l1_masked", [any_(2, 1, 5, 6)], smooth_l1_masked),
    case("l1_masked", [any_(2, 1, 5, 6)], l1_masked),
    case("ssim_masked", [any_(2, 1, 12, 13)], ssim_masked),
    case("soft_cross_entropy_masked", [wide(7, 6)], soft_cross_entropy_masked),
]
