"""Combined geometry encoding volume and its lookup (spec §11; paper Eq. (4), (12)–(13))."""

from __future__ import annotations

import torch
import torch.nn.functional as F

RADIUS = 4
LEVELS = 2


def _pool_pairs(t):
    """Mean of pairs ``(2j, 2j+1)`` along the last axis; an odd trailing element is dropped."""
    n = t.shape[-1] // 2
    return t[..., : 2 * n].reshape(*t.shape[:-1], n, 2).mean(-1)


def sample_1d(table, p):
    """Zero-padded linear sampling (spec §1.2) of ``table [M, C, L]`` at ``p [M, 1, T]`` (element
    units, no gradient) → ``[M, C, T]``: ``Σ_{j ∈ {⌊p⌋, ⌊p⌋+1}} v[j] (1 − |p − j|)``, ``v[j] = 0``
    outside ``[0, L−1]``."""
    m, c, length = table.shape
    p0 = torch.floor(p)
    w1 = p - p0
    w0 = 1.0 - w1
    i0 = p0.long()
    out = 0
    for idx, wt in ((i0, w0), (i0 + 1, w1)):
        inside = ((idx >= 0) & (idx <= length - 1)).to(table.dtype)
        g = torch.gather(table, 2, idx.clamp(0, length - 1).expand(m, c, idx.shape[-1]))
        out = out + g * (wt * inside)
    return out


class GeometryVolume:
    """Built once per pair from ``C_G [B, G, D, h, w]`` and the descriptors ``fl, fr [B, C, h, w]``."""

    def __init__(self, cost, fl, fr):
        b, g, d, h, w = cost.shape
        self.shape = (b, h, w)
        geo = cost.permute(0, 3, 4, 1, 2).reshape(b * h * w, g, d)
        corr = torch.einsum("bcyx,bcyz->byxz", fl, fr).reshape(b * h * w, 1, w)
        self.geometry = [geo]
        self.correlation = [corr]
        for _ in range(LEVELS - 1):
            self.geometry.append(_pool_pairs(self.geometry[-1]))
            self.correlation.append(_pool_pairs(self.correlation[-1]))

    def lookup(self, disp):
        """``[B, 162, h, w]`` for the disparity ``[B, 1, h, w]`` (1/4 units; detached here)."""
        b, h, w = self.shape
        disp = disp.detach().reshape(b * h * w, 1, 1)
        dx = torch.arange(-RADIUS, RADIUS + 1, dtype=disp.dtype).reshape(1, 1, -1)
        x = torch.arange(w, dtype=disp.dtype).reshape(1, 1, w, 1).expand(b, h, w, 1).reshape(b * h * w, 1, 1)
        outs = []
        for i in range(LEVELS):
            scale = 2 ** i
            geo = sample_1d(self.geometry[i], disp / scale + dx)
            corr = sample_1d(self.correlation[i], x / scale - disp / scale + dx)
            outs += [geo.reshape(b, h, w, -1), corr.reshape(b, h, w, -1)]
        return torch.cat(outs, dim=-1).permute(0, 3, 1, 2).contiguous()
