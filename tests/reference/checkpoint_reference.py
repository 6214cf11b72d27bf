#!/usr/bin/env python3
"""A state_dict saved the way users will save PyTorch checkpoints, for the Rust strict loader.

Writes ``tests/fixtures/checkpoint/torch_state_dict.safetensors`` with
``safetensors.torch.save_file`` (torch's own writer, not ours) from a small conv + batch-norm +
linear model wrapped in ``DataParallel``-style ``module.`` keys, so the file holds f32 weights,
biases, BatchNorm buffers and the i64 ``num_batches_tracked`` that the loader must skip.

Run from the repository root: ``.venv/bin/python tests/reference/checkpoint_reference.py``
"""

import torch
from safetensors.torch import save_file

from fixture_lib import REPO_ROOT

OUT = REPO_ROOT / "tests" / "fixtures" / "checkpoint" / "torch_state_dict.safetensors"


def main() -> None:
    torch.manual_seed(3)
    model = torch.nn.Sequential(torch.nn.Conv2d(2, 3, 3), torch.nn.BatchNorm2d(3), torch.nn.Flatten(), torch.nn.Linear(12, 4))
    state = {f"module.{k}": v.contiguous() for k, v in model.state_dict().items()}
    OUT.parent.mkdir(parents=True, exist_ok=True)
    save_file(state, str(OUT), metadata={"torch_version": torch.__version__, "format": "pt"})
    print(f"wrote {OUT.relative_to(REPO_ROOT)}: {sorted(state)}")


if __name__ == "__main__":
    main()
