"""Context (superpixel) upsampling (spec §9, §14.1)."""

from __future__ import annotations

import torch
import torch.nn.functional as F


def context_upsample(disp, weights):
    """``disp [B, 1, h, w]`` (already full-resolution units), softmax ``weights [B, 9, 4h, 4w]``:
    ``Σ_k W_k · nearest×4(unfold3x3(disp))_k`` → ``[B, 1, 4h, 4w]``."""
    b, _, h, w = disp.shape
    u = F.unfold(disp, 3, padding=1).reshape(b, 9, h, w)
    u = F.interpolate(u, (4 * h, 4 * w), mode="nearest")
    return (u * weights).sum(1, keepdim=True)
