"""Noise schedules, the bridge and the training / inference times (spec §15.3–§16, A3, A5, A8)."""

from __future__ import annotations

import math

import torch

BETA_MIN = 1e-9


def _sigmoid(x: float) -> float:
    return 1.0 / (1.0 + math.exp(-x))


def beta(schedule: dict, t: float) -> float:
    """β(t) in float64 (1 at t = 0, ~0 at t = 1)."""
    if schedule["kind"] == "linear":
        return 1.0 - t
    start, end, tau = schedule["start"], schedule["end"], schedule["tau"]
    vs, ve = _sigmoid(start / tau), _sigmoid(end / tau)
    o = _sigmoid((t * (end - start) + start) / tau)
    return min(max((ve - o) / (ve - vs), BETA_MIN), 1.0)


def bridge_weights(form: str, b: float):
    """``(a, c)`` of ``D_t = a·D_gt + c·D0``."""
    if form == "linear":
        return 1.0 - b, b
    assert form == "square_root", form
    return math.sqrt(1.0 - b), math.sqrt(b)


def bridge_state(gt4, d0, times, schedule, form):
    """Eq. (9) per sample (weights computed in float64, rounded to the tensors' dtype)."""
    w = torch.tensor([bridge_weights(form, beta(schedule, float(t))) for t in times], dtype=torch.float64)
    a = w[:, 0].to(gt4.dtype).reshape(-1, 1, 1, 1)
    c = w[:, 1].to(gt4.dtype).reshape(-1, 1, 1, 1)
    return a * gt4 + c * d0


def training_times(n: int, batch: int, gen: torch.Generator, dtype=torch.float32):
    """``t_k = (k + u_k)/N``, ``u ~ U[0,1)`` per sample and k: ``[N, B]`` in ``dtype`` (the values
    actually used are these rounded ones)."""
    u = torch.rand(n, batch, generator=gen, dtype=torch.float64)
    k = torch.arange(n, dtype=torch.float64)[:, None]
    return ((k + u) / n).to(dtype)


def sequence_weights(n: int):
    """IGEV's normalised γ' = 0.9^{15/(N−1)}, ``w_i = γ'^{N−i}``; N = 1 → [1]."""
    if n <= 1:
        return [1.0] * n
    g = 0.9 ** (15.0 / (n - 1))
    return [g ** (n - i) for i in range(1, n + 1)]
