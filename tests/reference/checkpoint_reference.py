#!/usr/bin/env python3
"""A state_dict saved the way users will save PyTorch checkpoints, for the Rust strict loader.

Writes ``tests/fixtures/checkpoint/torch_state_dict.safetensors`` with
``safetensors.torch.save_file`` (torch's own writer, not ours) from a small conv + batch-norm +
linear model wrapped in ``DataParallel``-style ``module.`` keys, so the file holds f32 weights,
biases, BatchNorm buffers and the i64 ``num_batches_tracked`` that the loader must skip. The
BatchNorm has seen three training batches first, so its running statistics are not 0 / 1.

Also writes ``tests/fixtures/checkpoint/torch_state_dict_io.safetensors`` (our deterministic
writer): ``input`` ``[2, 2, 4, 4]`` and ``output`` ``[2, 4]``, the eval-mode model's output on it,
which the Rust module loaded from the first file must reproduce.

Run from the repository root: ``.venv/bin/python tests/reference/checkpoint_reference.py``
"""

import torch
from safetensors.torch import save_file

from fixture_lib import REPO_ROOT, serialize

OUT = REPO_ROOT / "tests" / "fixtures" / "checkpoint" / "torch_state_dict.safetensors"
IO = OUT.with_name("torch_state_dict_io.safetensors")


def main() -> None:
    torch.manual_seed(3)
    model = torch.nn.Sequential(torch.nn.Conv2d(2, 3, 3), torch.nn.BatchNorm2d(3), torch.nn.Flatten(), torch.nn.Linear(12, 4))
    with torch.no_grad():
        for _ in range(3):
            model(torch.randn(4, 2, 4, 4) * 2.0 + 0.5)
    model.eval()
    x = torch.randn(2, 2, 4, 4)
    with torch.no_grad():
        y = model(x)
    state = {f"module.{k}": v.contiguous() for k, v in model.state_dict().items()}
    OUT.parent.mkdir(parents=True, exist_ok=True)
    save_file(state, str(OUT), metadata={"torch_version": torch.__version__, "format": "pt"})
    print(f"wrote {OUT.relative_to(REPO_ROOT)}: {sorted(state)}")
    IO.write_bytes(serialize({"input": x, "output": y}, {"torch_version": torch.__version__}))
    print(f"wrote {IO.relative_to(REPO_ROOT)}")


if __name__ == "__main__":
    main()
