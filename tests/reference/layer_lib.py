"""Shared machinery of the layer fixtures: the `LayerCase` type, parameter redrawing, evaluation.

See make_layer_fixtures.py for the file format.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

import torch
from torch import nn

from fixture_lib import DTYPES, REPO_ROOT, Input, sample_inputs, seed_of, serialize

LAYERS_DIR = REPO_ROOT / "tests" / "fixtures" / "layers"
GENERATOR = "tests/reference/make_layer_fixtures.py"


@dataclass(frozen=True)
class LayerCase:
    """A torch module and its forward over the inputs, mirroring one `LayerCase` of
    src/check/layer_cases/. `train` selects `module.train()` (BatchNorm batch statistics) or
    `module.eval()`."""

    name: str
    inputs: tuple[Input, ...]
    make: Callable[[], nn.Module]
    forward: Callable[..., torch.Tensor]
    train: bool = True


def layer_case(name: str, inputs: Sequence[Input], make: Callable[[], nn.Module],
               forward: Callable[..., torch.Tensor] | None = None, train: bool = True) -> LayerCase:
    """`forward` defaults to calling the module on the inputs."""
    return LayerCase(name, tuple(inputs), make, forward or (lambda m, *xs: m(*xs)), train)


def redraw(name: str, t: torch.Tensor, gen: torch.Generator) -> torch.Tensor:
    """The rule of `randomize` in src/check/layer_cases/mod.rs:
    2+ axes: uniform in ±1/sqrt(numel/shape[0]); a 1-axis `...weight` or `...running_var`:
    uniform in [0.5, 1.5); any other 1-axis tensor: uniform in [-0.5, 0.5)."""
    u = torch.rand(t.shape, generator=gen, dtype=torch.float64)
    if t.dim() >= 2:
        bound = 1.0 / max(t.numel() // max(t.shape[0], 1), 1) ** 0.5
        return (u * 2.0 - 1.0) * bound
    if name.endswith("weight") or name.endswith("running_var"):
        return 0.5 + u
    return u - 0.5


@torch.no_grad()
def randomize(module: nn.Module, gen: torch.Generator) -> None:
    """Redraws every parameter and float buffer (a module registered twice is drawn once)."""
    for name, p in module.named_parameters():
        p.copy_(redraw(name, p, gen))
    for name, b in module.named_buffers():
        if b.is_floating_point():
            b.copy_(redraw(name, b, gen))


def evaluate(c: LayerCase) -> dict[str, torch.Tensor]:
    """Runs `c` forward and backward in every dtype; returns the tensors to store, by key."""
    gen = torch.Generator().manual_seed(seed_of(c.name))
    master = c.make().double()
    master.train(c.train)
    randomize(master, gen)
    inputs64 = sample_inputs(c, gen)
    with torch.no_grad():
        out_shape = c.forward(copy.deepcopy(master), *inputs64).shape
    grad_out64 = torch.randn(out_shape, generator=gen, dtype=torch.float64)

    tensors: dict[str, torch.Tensor] = {}
    for prefix, dtype in DTYPES.items():
        module = copy.deepcopy(master).to(dtype)
        for key, value in module.state_dict().items():
            if value.is_floating_point():
                tensors[f"{prefix}.state.{key}"] = value.detach().clone()
        xs = [x.to(dtype).detach().requires_grad_(True) for x in inputs64]
        out = c.forward(module, *xs)
        assert out.dtype == dtype and out.shape == out_shape, c.name
        out.backward(grad_out64.to(dtype))
        for i, x in enumerate(xs):
            tensors[f"{prefix}.x{i}"] = x.detach()
            tensors[f"{prefix}.grad_x{i}"] = x.grad if x.grad is not None else torch.zeros_like(x)
        for name, p in module.named_parameters():
            tensors[f"{prefix}.grad.{name}"] = p.grad if p.grad is not None else torch.zeros_like(p)
        tensors[f"{prefix}.out"] = out.detach()
        tensors[f"{prefix}.grad_out"] = grad_out64.to(dtype)
    return tensors


def write_layer_cases(cases: Sequence[LayerCase], out_dir: Path, check: bool = False) -> list[str]:
    """Evaluates and writes (or, with `check`, compares) one fixture per case; returns the names
    whose file is missing or differs."""
    out_dir.mkdir(parents=True, exist_ok=True)
    stale = []
    for c in cases:
        tensors = evaluate(c)
        metadata = {"torch_version": torch.__version__, "case": c.name, "generator": GENERATOR,
                    "num_inputs": str(len(c.inputs)), "mode": "train" if c.train else "eval"}
        blob = serialize(tensors, metadata)
        path = out_dir / f"{c.name}.safetensors"
        same = path.exists() and path.read_bytes() == blob
        if not same:
            stale.append(c.name)
            if not check:
                path.write_bytes(blob)
        params = sum(v.numel() for k, v in tensors.items() if k.startswith("f64.grad."))
        status = "ok" if same else ("STALE" if check else "written")
        print(f"{c.name:<28} params {params:>7}  out {list(tensors['f64.out'].shape)!s:<18} {len(blob):>8} B  {status}")
    return stale
