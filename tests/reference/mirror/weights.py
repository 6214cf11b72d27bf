"""Fixture weights from a formula (README.md, "Fixture weights"), so that the network fixtures need
not store them: the Rust side regenerates every value exactly with integer arithmetic.

For a tensor named ``name`` (its ``named_parameters()`` / ``named_buffers()`` name; a tensor
registered under two names is drawn once, under the name these report) and flat row-major index
``j``::

    key = (crc32(name.encode("utf-8")) << 32) | j          # u64, j < 2^32
    z   = splitmix64(key)                                   # the standard finaliser, mod 2^64
    u   = (z >> 11) / 2^53                                  # f64 in [0, 1), exact

then the ``layer_lib.redraw`` range rule in f64 (``value``), times ``CLASSIFIER_GAIN`` in f64 for
``classifier.weight``, rounded once to f32.
"""

from __future__ import annotations

import math
import zlib

import numpy as np
import torch
from torch import nn

MASK64 = (1 << 64) - 1
GOLDEN = 0x9E3779B97F4A7C15
MUL1 = 0xBF58476D1CE4E5B9
MUL2 = 0x94D049BB133111EB
CLASSIFIER_GAIN = 30.0  # classifier.weight ×30 so that the soft-argmin is not ~uniform
SCALED = {"classifier.weight": CLASSIFIER_GAIN}


def name_hash(name: str) -> int:
    """CRC-32 (IEEE 802.3, zlib's) of the UTF-8 name."""
    return zlib.crc32(name.encode("utf-8")) & 0xFFFFFFFF


# ---- pure-Python-int reference (used by the self-check) ------------------------------------


def splitmix64_ref(key: int) -> int:
    z = (key + GOLDEN) & MASK64
    z = ((z ^ (z >> 30)) * MUL1) & MASK64
    z = ((z ^ (z >> 27)) * MUL2) & MASK64
    return z ^ (z >> 31)


def uniform_ref(name: str, j: int) -> float:
    assert 0 <= j < 1 << 32
    return (splitmix64_ref((name_hash(name) << 32) | j) >> 11) / 2.0 ** 53


def value_ref(name: str, shape: tuple, j: int) -> float:
    """The f64 value (before the f32 rounding) of element ``j``, in plain Python floats."""
    u = uniform_ref(name, j)
    if len(shape) >= 2:
        numel = math.prod(shape)
        v = (2.0 * u - 1.0) * bound(numel, shape[0])
    elif name.endswith("weight") or name.endswith("running_var"):
        v = 0.5 + u
    else:
        v = u - 0.5
    return v * SCALED.get(name, 1.0)


# ---- vectorised (numpy uint64 arrays: wrapping arithmetic) -----------------------------------


def uniforms(name: str, n: int) -> np.ndarray:
    """``u`` for ``j = 0 .. n-1`` as an f64 array."""
    assert 0 < n <= 1 << 32
    z = np.arange(n, dtype=np.uint64) | np.uint64(name_hash(name) << 32)
    z = z + np.uint64(GOLDEN)  # uint64 arrays wrap mod 2^64 (no warning for array ops)
    z = (z ^ (z >> np.uint64(30))) * np.uint64(MUL1)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(MUL2)
    z = z ^ (z >> np.uint64(31))
    return (z >> np.uint64(11)).astype(np.float64) * (1.0 / 2.0 ** 53)  # < 2^53: exact


def bound(numel: int, rows: int) -> float:
    """1/sqrt(fan), fan = numel/shape[0] (at least 1); ``math.sqrt`` is correctly rounded."""
    return 1.0 / math.sqrt(max(numel // max(rows, 1), 1))


def values(name: str, shape: tuple) -> np.ndarray:
    """The f64 values (before the f32 rounding) of a tensor, row-major, shaped ``shape``."""
    numel = math.prod(shape)
    u = uniforms(name, numel)
    if len(shape) >= 2:
        v = (2.0 * u - 1.0) * bound(numel, shape[0])
    elif name.endswith("weight") or name.endswith("running_var"):
        v = 0.5 + u
    else:
        v = u - 0.5
    if name in SCALED:
        v = v * SCALED[name]
    return v.reshape(shape)


def named_tensors(module: nn.Module):
    """``(name, tensor)`` of every parameter then every float buffer, each tensor once (as
    ``layer_lib.randomize`` walks them)."""
    for name, p in module.named_parameters():
        yield name, p
    for name, b in module.named_buffers():
        if b.is_floating_point():
            yield name, b


@torch.no_grad()
def formula_init(module: nn.Module) -> None:
    """Sets every parameter and float buffer of ``module`` from the formula (f64 → its dtype)."""
    for name, t in named_tensors(module):
        assert t.numel() > 0, name
        v = torch.from_numpy(values(name, tuple(t.shape)).astype(np.float32))  # round to nearest even
        t.copy_(v.to(t.dtype))


def self_check() -> list[tuple]:
    """Vectorised vs pure-Python-int reference on a few (name, j); returns worked examples
    ``(name, shape, j, z, u, f64 value, f32 value)``."""
    examples = []
    cases = [("feature.conv_stem.weight", (16, 3, 3, 3), (0, 1, 2, 431)),
             ("cnet.layer2.0.norm3.running_var", (48,), (0, 1, 47)),
             ("update_block.disp_head.conv2.bias", (1,), (0,)),
             ("classifier.weight", (1, 8, 3, 3, 3), (0, 1, 215)),
             ("x", (3, 1 << 20), ((1 << 20) * 3 - 1,))]
    for name, shape, js in cases:
        vec = values(name, shape).reshape(-1)
        u = uniforms(name, math.prod(shape))
        for j in js:
            z = splitmix64_ref((name_hash(name) << 32) | j)
            assert u[j] == uniform_ref(name, j), (name, j, u[j], uniform_ref(name, j))
            ref = value_ref(name, shape, j)
            assert vec[j] == ref, (name, j, vec[j], ref)
            assert torch.tensor(ref, dtype=torch.float64).to(torch.float32).item() == float(np.float32(ref))
            examples.append((name, shape, j, z, float(u[j]), ref, float(np.float32(ref))))
    # The standard splitmix64 sequence from state 0 (first outputs of Vigna's splitmix64.c).
    assert splitmix64_ref(0) == 0xE220A8397B1DCDAF
    assert splitmix64_ref(GOLDEN) == 0x6E789E6AA1B965F4
    return examples
