"""The total loss of spec §17: 1.0·SmoothL1(init) + Σ γ'-weighted L1 + 0.5·(1 − SSIM)."""

from __future__ import annotations

import torch
import torch.nn.functional as F

from .bridge import sequence_weights

LAMBDA_INIT = 1.0
LAMBDA_SSIM = 0.5


def valid_mask(gt, valid, max_disp):
    """§17.1: ``valid ≥ 0.5`` and ``|gt| < max_disp`` (and finite)."""
    return (valid >= 0.5) & (gt.abs() < max_disp) & torch.isfinite(gt)


def gaussian_window(dtype):
    c = torch.arange(11, dtype=torch.float64) - 5.0
    g = torch.exp(-(c ** 2) / (2 * 1.5 ** 2))
    g = g / g.sum()
    return torch.outer(g, g).to(dtype)[None, None]


def ssim_loss(pred, gt, mask, data_range):
    """§17.4: maps divided by ``data_range``; invalid GT replaced by the detached prediction;
    11x11 Gaussian (σ 1.5), zero-padded same filtering; ``1 − mean_valid SSIM``."""
    p = pred / data_range
    g = torch.where(mask, gt / data_range, p.detach())
    w = gaussian_window(pred.dtype)

    def blur(x):
        return F.conv2d(x, w, padding=5)

    mu_p, mu_g = blur(p), blur(g)
    var_p = blur(p * p) - mu_p ** 2
    var_g = blur(g * g) - mu_g ** 2
    cov = blur(p * g) - mu_p * mu_g
    c1, c2 = 0.01 ** 2, 0.03 ** 2
    ssim = ((2 * mu_p * mu_g + c1) * (2 * cov + c2)) / ((mu_p ** 2 + mu_g ** 2 + c1) * (var_p + var_g + c2))
    return 1.0 - ssim[mask].mean()


def total_loss(d0_full, preds, gt, valid, max_disp):
    """Returns ``{"init", "seq", "ssim", "total"}`` (0-d tensors). Pooled means over the valid
    pixels of the whole batch. The SSIM term is on the final prediction only; its data range is
    ``max_disp`` (192 for igev/dmio, as §17.4)."""
    mask = valid_mask(gt, valid, max_disp)
    gt_clean = torch.where(mask, gt, torch.zeros_like(gt))
    init = F.smooth_l1_loss(d0_full[mask], gt_clean[mask], beta=1.0, reduction="mean")
    seq = 0
    for wt, p in zip(sequence_weights(len(preds)), preds):
        seq = seq + wt * (p[mask] - gt_clean[mask]).abs().mean()
    ssim = ssim_loss(preds[-1], gt_clean, mask, float(max_disp))
    total = LAMBDA_INIT * init + seq + LAMBDA_SSIM * ssim
    return {"init": init, "seq": seq, "ssim": ssim, "total": total}
