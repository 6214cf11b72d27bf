"""Shared machinery of the fixture generator: input domains, the `Case` type and the writer.

See make_fixtures.py for the file format.
"""

from __future__ import annotations

import json
import struct
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

import torch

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


