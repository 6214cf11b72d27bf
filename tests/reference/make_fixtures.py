#!/usr/bin/env python3
"""PyTorch reference fixtures for the op cases of ``src/check/cases.rs``.

Every case of the Rust registry (``dmio::check::cases::all_cases``) is mirrored here under the
same name, with the same input shapes, the same input domains and the same computation written
in torch. For each case this script writes ONE safetensors file

    tests/fixtures/ops/<name>.safetensors

holding, for each dtype prefix ``f32`` and ``f64`` (all tensors contiguous, in that dtype):

    <dtype>.x0, <dtype>.x1, ...            the inputs, in order
    <dtype>.out                            the output of the computation
    <dtype>.grad_out                       the upstream gradient fed to backward
    <dtype>.grad_x0, <dtype>.grad_x1, ...  the gradient of each input

A 0-d tensor is stored with shape ``[]``. Both dtypes use the same float64 input values and the
same float64 ``grad_out`` (cast to float32 for the ``f32`` entries); the ``f32`` outputs and
gradients are computed by torch in float32. The header metadata (all strings) is

    torch_version  torch.__version__
    case           the case name
    generator      "tests/reference/make_fixtures.py"
    num_inputs     the number of inputs

Values are drawn per case from a ``torch.Generator`` seeded with ``zlib.crc32(name)``: each input
in order as raw = uniform[-2, 2) in float64, mapped by its domain exactly like ``Domain::sample``
in cases.rs; then ``grad_out`` as a standard normal in float64. The Rust tests read the inputs
from the fixture, so the values need not equal Rust's own RNG stream, only respect the domain.

The files are written by a small serializer of our own (the safetensors format is 8 bytes of
little-endian header length, a JSON header padded with spaces to a multiple of 8, then the raw
little-endian data) because ``safetensors.torch.save`` orders the metadata from a hash map,
which makes re-runs differ byte-wise. Tensors are laid out in sorted name order, so re-running
the script gives identical files. Files in ``tests/fixtures/ops/`` that no longer correspond to
a case are deleted.

Usage (from the repository root):

    .venv/bin/python tests/reference/make_fixtures.py          # (re)write every fixture
    .venv/bin/python tests/reference/make_fixtures.py --check  # exit 1 if any fixture is stale

To add cases: append ``Case``s to a section list (or add a new section, e.g. ``SPATIAL_CASES``)
and list it in ``SECTIONS``; ``write_cases`` is generic over any list of cases.
"""

from __future__ import annotations

import argparse
import json
import struct
import sys
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
import torch
import torch.nn.functional as F

REPO_ROOT = Path(__file__).resolve().parents[2]
OPS_DIR = REPO_ROOT / "tests" / "fixtures" / "ops"
GENERATOR = "tests/reference/make_fixtures.py"

# Prefix of the stored keys -> torch dtype.
DTYPES = {"f32": torch.float32, "f64": torch.float64}


# --------------------------------------------------------------------------------------------
# Input domains (mirror `Domain::sample` in src/check/cases.rs).
# --------------------------------------------------------------------------------------------


def _any(raw: torch.Tensor) -> torch.Tensor:
    """Uniform in [-2, 2)."""
    return raw


def _positive(raw: torch.Tensor) -> torch.Tensor:
    """Uniform in [0.5, 2)."""
    return 0.5 + (raw + 2.0) * 0.375


def _away_from_zero(raw: torch.Tensor) -> torch.Tensor:
    """|x| in [0.1, 2) with either sign: `(0.1 + |x| * 0.95).copysign(x)`."""
    return torch.copysign(0.1 + raw.abs() * 0.95, raw)


def _away_from_half(raw: torch.Tensor) -> torch.Tensor:
    """Uniform in [-2, 2) but at least 0.05 from ±0.5: near ones move by `0.1.copysign(x)`."""
    near = ((raw.abs() - 0.5).abs() < 0.05)
    return torch.where(near, raw + torch.copysign(torch.full_like(raw, 0.1), raw), raw)


def _wide(raw: torch.Tensor) -> torch.Tensor:
    """Uniform in [-30, 30)."""
    return raw * 15.0


DOMAINS: dict[str, Callable[[torch.Tensor], torch.Tensor]] = {
    "Any": _any,
    "Positive": _positive,
    "AwayFromZero": _away_from_zero,
    "AwayFromHalf": _away_from_half,
    "Wide": _wide,
}


@dataclass(frozen=True)
class Input:
    """One input of a case: its shape and the name of its `Domain`."""

    shape: tuple[int, ...]
    domain: str = "Any"


@dataclass(frozen=True)
class Case:
    """A named computation over its inputs, mirroring one `OpCase` of cases.rs."""

    name: str
    inputs: tuple[Input, ...]
    fn: Callable[..., torch.Tensor]


def case(name: str, inputs: Sequence[Input], fn: Callable[..., torch.Tensor]) -> Case:
    return Case(name, tuple(inputs), fn)


def any_(*shape: int) -> Input:
    return Input(tuple(shape), "Any")


def pos(*shape: int) -> Input:
    return Input(tuple(shape), "Positive")


def away_zero(*shape: int) -> Input:
    return Input(tuple(shape), "AwayFromZero")


def away_half(*shape: int) -> Input:
    return Input(tuple(shape), "AwayFromHalf")


def wide(*shape: int) -> Input:
    return Input(tuple(shape), "Wide")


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

OPS_CASES: list[Case] = [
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

# Every section written into tests/fixtures/ops/. A later section (convolutions, norms,
# pooling, sampling) is a list of `Case`s appended here.
SECTIONS: list[tuple[str, list[Case]]] = [
    ("ops", OPS_CASES),
]


# --------------------------------------------------------------------------------------------
# Generic evaluation and writing.
# --------------------------------------------------------------------------------------------


def seed_of(name: str) -> int:
    """A stable per-case seed (independent of Python's hash randomization)."""
    return zlib.crc32(name.encode("utf-8"))


def sample_inputs(c: Case, gen: torch.Generator) -> list[torch.Tensor]:
    """The float64 inputs of `c`, each raw = uniform[-2, 2) mapped by its domain."""
    out = []
    for inp in c.inputs:
        raw = torch.rand(inp.shape, generator=gen, dtype=torch.float64) * 4.0 - 2.0
        out.append(DOMAINS[inp.domain](raw))
    return out


def evaluate(c: Case) -> dict[str, torch.Tensor]:
    """Runs `c` forward and backward in every dtype; returns the tensors to store, by key."""
    gen = torch.Generator().manual_seed(seed_of(c.name))
    inputs64 = sample_inputs(c, gen)
    with torch.no_grad():
        out_shape = c.fn(*inputs64).shape
    grad_out64 = torch.randn(out_shape, generator=gen, dtype=torch.float64)

    tensors: dict[str, torch.Tensor] = {}
    for prefix, dtype in DTYPES.items():
        xs = [x.to(dtype).detach().requires_grad_(True) for x in inputs64]
        out = c.fn(*xs)
        grad_out = grad_out64.to(dtype)
        assert out.dtype == dtype, f"{c.name}: output dtype {out.dtype}, expected {dtype}"
        assert out.shape == grad_out.shape
        out.backward(grad_out)
        for i, x in enumerate(xs):
            tensors[f"{prefix}.x{i}"] = x.detach()
            # An input that does not reach the output has no grad; store zeros like dmio would.
            grad = x.grad if x.grad is not None else torch.zeros_like(x)
            tensors[f"{prefix}.grad_x{i}"] = grad
        tensors[f"{prefix}.out"] = out.detach()
        tensors[f"{prefix}.grad_out"] = grad_out
    return tensors


_ST_DTYPE = {torch.float32: ("F32", "<f4"), torch.float64: ("F64", "<f8")}


def serialize(tensors: dict[str, torch.Tensor], metadata: dict[str, str]) -> bytes:
    """The safetensors encoding of `tensors`, deterministic byte for byte.

    Layout: u64 LE header length, JSON header (`__metadata__` first, then tensors in sorted
    name order, keys sorted) padded with spaces to a multiple of 8, then the data in the same
    order, little-endian, contiguous.
    """
    header: dict[str, object] = {"__metadata__": dict(sorted(metadata.items()))}
    chunks = []
    offset = 0
    for key in sorted(tensors):
        t = tensors[key].detach().contiguous()
        st_dtype, np_dtype = _ST_DTYPE[t.dtype]
        data = t.numpy().astype(np_dtype, copy=False).tobytes(order="C")
        header[key] = {"dtype": st_dtype, "shape": list(t.shape), "data_offsets": [offset, offset + len(data)]}
        chunks.append(data)
        offset += len(data)
    head = json.dumps(header, separators=(",", ":")).encode("utf-8")
    head += b" " * (-len(head) % 8)
    return struct.pack("<Q", len(head)) + head + b"".join(chunks)


def case_metadata(c: Case) -> dict[str, str]:
    return {
        "torch_version": torch.__version__,
        "case": c.name,
        "generator": GENERATOR,
        "num_inputs": str(len(c.inputs)),
    }


def summary(c: Case, tensors: dict[str, torch.Tensor], size: int) -> str:
    shapes = " ".join(f"{i.domain}{list(i.shape)}" for i in c.inputs)
    return f"{c.name:<20} in: {shapes:<40} out: {list(tensors['f64.out'].shape)!s:<14} {size:>6} B"


def write_cases(cases: Sequence[Case], out_dir: Path, check: bool = False) -> list[str]:
    """Evaluates and writes (or, with `check`, compares) one fixture per case.

    Returns the names of the cases whose file is missing or differs (only meaningful with
    `check`; without it every file is (re)written).
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    stale = []
    for c in cases:
        tensors = evaluate(c)
        blob = serialize(tensors, case_metadata(c))
        path = out_dir / f"{c.name}.safetensors"
        same = path.exists() and path.read_bytes() == blob
        if not same:
            stale.append(c.name)
            if not check:
                path.write_bytes(blob)
        status = "ok" if same else ("STALE" if check else "written")
        print(f"{summary(c, tensors, len(blob))}  {status}")
    return stale


def prune(out_dir: Path, names: set[str], check: bool = False) -> list[Path]:
    """Deletes (or, with `check`, lists) fixture files that correspond to no case."""
    extra = sorted(p for p in out_dir.glob("*.safetensors") if p.stem not in names)
    for p in extra:
        print(f"{p.stem:<20} no such case: {'STALE' if check else 'deleted'}")
        if not check:
            p.unlink()
    return extra


def configure_torch() -> None:
    torch.set_num_threads(2)
    torch.use_deterministic_algorithms(True)
    torch.manual_seed(0)  # nothing should use the global RNG; pin it anyway


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="write nothing; exit 1 if any fixture is stale")
    args = parser.parse_args(argv)
    configure_torch()

    all_cases = [c for _, cases in SECTIONS for c in cases]
    names = [c.name for c in all_cases]
    duplicates = sorted({n for n in names if names.count(n) > 1})
    assert not duplicates, f"duplicate case names: {duplicates}"

    stale: list[str] = []
    for section, cases in SECTIONS:
        print(f"== {section}: {len(cases)} cases -> {OPS_DIR.relative_to(REPO_ROOT)}/")
        stale += write_cases(cases, OPS_DIR, check=args.check)
    extra = prune(OPS_DIR, set(names), check=args.check)

    total = sum(p.stat().st_size for p in OPS_DIR.glob("*.safetensors"))
    print(f"== {len(all_cases)} cases, {total} bytes in {OPS_DIR.relative_to(REPO_ROOT)}/ (torch {torch.__version__})")
    if args.check and (stale or extra):
        print(f"stale fixtures: {len(stale)} differ/missing, {len(extra)} extra; rerun without --check")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
