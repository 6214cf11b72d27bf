#!/usr/bin/env python3
"""PyTorch reference fixtures for the op cases of ``src/check/cases/``.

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
in src/check/cases/mod.rs; then ``grad_out`` as a standard normal in float64. The Rust tests read the inputs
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
import sys
from typing import Sequence

import torch

import basic_cases
import conv_cases
import loss_cases
import norm_pool_cases
import sampling_cases
from fixture_lib import OPS_DIR, REPO_ROOT, configure_torch, prune, write_cases

# Every section written into tests/fixtures/ops/, one module per case family of
# src/check/cases/, in the order of `all_cases`.
SECTIONS = [
    ("basic", basic_cases.CASES),
    ("conv", conv_cases.CASES),
    ("norm_pool", norm_pool_cases.CASES),
    ("sampling", sampling_cases.CASES),
    ("loss", loss_cases.CASES),
]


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
