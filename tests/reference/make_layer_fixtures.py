#!/usr/bin/env python3
"""PyTorch reference fixtures for the layer cases of ``src/check/layer_cases/``.

Every case of the Rust registry (``dmio::check::layer_cases::all_layer_cases``) is mirrored here
under the same name: the same module written in torch (our own torch code, following IGEV /
RAFT-Stereo / Restormer / Agent-Attention as the spec describes them), the same input shapes and
domains. For each case this script writes ONE safetensors file

    tests/fixtures/layers/<name>.safetensors

holding, for each dtype prefix ``f32`` and ``f64``:

    <dtype>.state.<key>                    every float entry of the module's state_dict, as used
    <dtype>.x0, <dtype>.x1, ...            the inputs, in order
    <dtype>.out                            the output of the forward
    <dtype>.grad_out                       the upstream gradient fed to backward
    <dtype>.grad_x0, ...                   the gradient of each input
    <dtype>.grad.<name>                    the gradient of each parameter (named_parameters)

Metadata: ``torch_version``, ``case``, ``generator``, ``num_inputs``, ``mode`` (train / eval).

Values: per case a ``torch.Generator`` seeded with ``zlib.crc32(name)`` draws, in float64, first
every parameter and float buffer (``layer_lib.redraw``: the same rule as Rust's ``randomize``),
then the inputs (as in make_fixtures.py), then ``grad_out``. The ``f32`` entries are the float64
values rounded; the f32 outputs and gradients are computed by torch in float32. Byte-identical on
re-runs. Files in ``tests/fixtures/layers/`` without a case are deleted.

Usage (from the repository root):

    .venv/bin/python tests/reference/make_layer_fixtures.py          # (re)write every fixture
    .venv/bin/python tests/reference/make_layer_fixtures.py --check  # exit 1 if any is stale
"""

from __future__ import annotations

import argparse
import sys
from typing import Sequence

import torch

import layers_attention
import layers_basic
import layers_blocks
import layers_recurrent
from fixture_lib import REPO_ROOT, configure_torch, prune
from layer_lib import LAYERS_DIR, write_layer_cases

# One module per family of src/check/layer_cases/, in the order of `all_layer_cases`.
SECTIONS = [
    ("basic", layers_basic.CASES),
    ("blocks", layers_blocks.CASES),
    ("recurrent", layers_recurrent.CASES),
    ("attention", layers_attention.CASES),
]


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="write nothing; exit 1 if any fixture is stale")
    parser.add_argument("--only", help="evaluate only this section")
    args = parser.parse_args(argv)
    configure_torch()

    names = [c.name for _, cases in SECTIONS for c in cases]
    duplicates = sorted({n for n in names if names.count(n) > 1})
    assert not duplicates, f"duplicate case names: {duplicates}"

    stale: list[str] = []
    for section, cases in SECTIONS:
        if args.only and section != args.only:
            continue
        print(f"== {section}: {len(cases)} cases -> {LAYERS_DIR.relative_to(REPO_ROOT)}/")
        stale += write_layer_cases(cases, LAYERS_DIR, check=args.check)
    extra = [] if args.only else prune(LAYERS_DIR, set(names), check=args.check)
    total = sum(p.stat().st_size for p in LAYERS_DIR.glob("*.safetensors"))
    print(f"== {len(names)} cases, {total} bytes in {LAYERS_DIR.relative_to(REPO_ROOT)}/ (torch {torch.__version__})")
    if args.check and (stale or extra):
        print(f"stale fixtures: {len(stale)} differ/missing, {len(extra)} extra; rerun without --check")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
