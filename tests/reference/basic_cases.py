"""Torch mirrors of the foundation op cases, `src/check/cases/basic.rs`, in the same order."""

from __future__ import annotations

from typing import Sequence

import torch
import torch.nn.functional as F

from fixture_lib import Case, any_, away_half, away_zero, case, pos, wide

# --------------------------------------------------------------------------------------------
# Torch spellings of dmio ops whose torch form differs.
# --------------------------------------------------------------------------------------------


def pad(x: torch.Tensor, pads: Sequence[tuple[int, int]], value: float) -> torch.Tensor:
    """dmio `pad`: `pads` is one (before, after) pair per axis in axis order.

    F.pad wants the pairs last axis first, flattened.
    """
    assert len(pads) == x.dim()
    flat = [p for pair in reversed(pads) for p in pair]
    return F.pad(x, flat, mode="constant", value=value)


def gather(x: torch.Tensor, axis: int, index: Sequence[int], index_shape: Sequence[int]) -> torch.Tensor:
    """dmio `gather(axis, index, index_shape)`: torch.gather with a flat index reshaped."""
    idx = torch.tensor(index, dtype=torch.int64).reshape(index_shape)
    return torch.gather(x, axis, idx)


def index_select(x: torch.Tensor, axis: int, indices: Sequence[int]) -> torch.Tensor:
    return torch.index_select(x, axis, torch.tensor(indices, dtype=torch.int64))


def smish(x: torch.Tensor) -> torch.Tensor:
    """SMISH, eq. (6): x·tanh(ln(1 + σ(x))), built from torch primitives."""
    return x * torch.tanh(torch.log(1.0 + torch.sigmoid(x)))


def split_case(x: torch.Tensor) -> torch.Tensor:
    parts = torch.split(x, [2, 3], dim=0)
    return parts[0].sum(dim=0) * parts[1].sum(dim=0)


# --------------------------------------------------------------------------------------------
# The cases, in the order of `all_cases` in src/check/cases.rs.
# --------------------------------------------------------------------------------------------

CASES: list[Case] = [
    # Broadcasting arithmetic.
    case("add", [any_(2, 3, 4), any_(2, 3, 4)], lambda a, b: a + b),
    case("add_broadcast", [any_(2, 1, 4), any_(3, 1)], lambda a, b: a + b),
    case("sub_broadcast", [any_(3), any_(2, 1, 3)], lambda a, b: a - b),
    case("mul_broadcast", [any_(4, 1, 5), any_(1, 3, 1)], lambda a, b: a * b),
    case("mul_scalar_tensor", [any_(2, 3), any_()], lambda a, b: a * b),
    case("div_broadcast", [any_(2, 3, 4), pos(3, 1)], lambda a, b: a / b),
    case("mul_self", [any_(3, 4)], lambda x: x * x),
    case("neg", [any_(2, 5)], lambda x: -x),
    case("add_scalar", [any_(2, 5)], lambda x: x + 1.5),
    case("mul_scalar", [any_(2, 5)], lambda x: x * -0.75),
    # Pointwise maths.
    case("exp", [any_(3, 4)], torch.exp),
    case("log", [pos(3, 4)], torch.log),
    case("sqrt", [pos(3, 4)], torch.sqrt),
    case("pow", [pos(3, 4)], lambda x: x**2.5),
    case("abs", [away_zero(3, 4)], torch.abs),
    case("clamp", [away_half(4, 5)], lambda x: torch.clamp(x, -0.5, 0.5)),
    # Matrix products.
    case("matmul_2d", [any_(5, 7), any_(7, 3)], torch.matmul),
    case("matmul_batched", [any_(2, 4, 3), any_(2, 3, 5)], torch.matmul),
    case("matmul_broadcast", [any_(3, 1, 4, 2), any_(2, 2, 3)], torch.matmul),
    case("matmul_vector_like", [any_(1, 6), any_(6, 1)], torch.matmul),
    # Reductions. (amax splits the gradient among ties, dmio sends it to the first maximum;
    # continuous random inputs have no ties, which `write_cases` does not need to check.)
    case("sum_axis", [any_(3, 4, 5)], lambda x: x.sum(dim=[1], keepdim=False)),
    case("sum_axes_keepdim", [any_(2, 3, 4, 5)], lambda x: x.sum(dim=[0, 2], keepdim=True)),
    case("sum_all", [any_(3, 4)], lambda x: x.sum()),
    case("mean_axes", [any_(2, 3, 4)], lambda x: x.mean(dim=[-1, 0], keepdim=False)),
    case("mean_keepdim", [any_(2, 3, 4)], lambda x: x.mean(dim=[1], keepdim=True)),
    case("max_axis", [any_(3, 5, 4)], lambda x: torch.amax(x, dim=[1], keepdim=False)),
    case("max_axes_keepdim", [any_(2, 3, 4)], lambda x: torch.amax(x, dim=[0, 2], keepdim=True)),
    # Softmax.
    case("softmax_last", [any_(3, 5)], lambda x: torch.softmax(x, dim=-1)),
    case("softmax_middle", [any_(2, 4, 3)], lambda x: torch.softmax(x, dim=1)),
    case("log_softmax_last", [any_(3, 5)], lambda x: torch.log_softmax(x, dim=-1)),
    case("log_softmax_first", [any_(4, 3)], lambda x: torch.log_softmax(x, dim=0)),
    # Rearrangements.
    case("reshape", [any_(2, 3, 4)], lambda x: x.reshape(4, 6) * x.reshape(4, 6)),
    case("permute", [any_(2, 3, 4)], lambda x: x.permute(2, 0, 1)),
    case("transpose", [any_(3, 5)], lambda x: x.transpose(0, 1)),
    case("concat", [any_(2, 3), any_(2, 1), any_(2, 4)], lambda a, b, c: torch.cat([a, b, c], dim=1)),
    case("split", [any_(5, 3)], split_case),
    case("narrow", [any_(4, 6)], lambda x: x.narrow(1, 2, 3)),
    case("pad", [any_(2, 3, 4)], lambda x: pad(x, [(0, 0), (1, 2), (2, 1)], 0.25)),
    case("index_select", [any_(4, 3)], lambda x: index_select(x, 0, [3, 0, 3, 1])),
    case("gather", [any_(3, 4)], lambda x: gather(x, 1, [0, 3, 3, 1, 2, 2, 0, 0, 1], [3, 3])),
    # Activations.
    case("relu", [away_zero(3, 4)], torch.relu),
    case("leaky_relu", [away_zero(3, 4)], lambda x: F.leaky_relu(x, 0.01)),
    case("sigmoid", [any_(3, 4)], torch.sigmoid),
    case("tanh", [any_(3, 4)], torch.tanh),
    case("gelu", [any_(3, 4)], F.gelu),  # approximate="none": the erf form
    case("softplus", [any_(3, 4)], F.softplus),  # beta=1, threshold=20
    case("softplus_wide", [wide(4, 5)], F.softplus),
    case("sigmoid_wide", [wide(4, 5)], torch.sigmoid),
    case("smish", [any_(3, 4)], smish),
    case("smish_wide", [wide(4, 5)], smish),
]
