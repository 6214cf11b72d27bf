#!/usr/bin/env python3
"""Whole-network timing: ours (`cargo bench --bench network`) against the PyTorch mirror
(`tests/reference/mirror`), same cases, same machine, same run, 2 threads each; every case in its
own process so that the peak resident set is the case's own.

Cases (issue 5, item 7):
  infer  the `dmio` preset, one 256x512 pair, N = 8, inference (no autograd)
  train  the `tiny` preset, one step (forward, backward, grad-norm clip, AdamW) on 2 x 128x256

Run from the repository root:  .venv/bin/python benches/torch_network.py
Prints per case: ours s / MiB, torch s / MiB, and the ratios (ours / torch), then our per-stage
breakdown.
"""

from __future__ import annotations

import os
import resource
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def torch_case(case: str) -> None:
    """Runs one case in this process and prints `<case> <seconds> <peak RSS MiB>`."""
    sys.path.insert(0, str(ROOT / "tests" / "reference"))
    import torch

    from mirror.config import Config
    from mirror.loss import total_loss
    from mirror.network import DMIO

    torch.set_num_threads(2)
    torch.manual_seed(0)
    gen = torch.Generator().manual_seed(1)
    if case == "infer":
        model = DMIO(Config.preset_named("dmio")).eval()
        left = torch.rand(1, 3, 256, 512, generator=gen) * 255
        right = torch.rand(1, 3, 256, 512, generator=gen) * 255
        start = time.perf_counter()
        out = model.infer(left, right, iters=8)
        elapsed = time.perf_counter() - start
        assert out.shape == (1, 1, 256, 512)
    else:
        cfg = Config.preset_named("tiny")
        model = DMIO(cfg).set_training_mode()
        b = 4 if case == "train4" else 2
        left = torch.rand(b, 3, 128, 256, generator=gen) * 255
        right = torch.rand(b, 3, 128, 256, generator=gen) * 255
        gt = torch.full((b, 1, 128, 256), 20.0)
        valid = torch.ones(b, 1, 128, 256)
        opt = torch.optim.AdamW(model.parameters(), lr=2e-4, weight_decay=1e-5, eps=1e-8)
        n = cfg.train_iters
        times = [[(k + 0.5) / n] * b for k in range(n)]
        start = time.perf_counter()
        d0_full, preds = model.train_forward(left, right, gt, valid, times=times, iters=n)
        loss = total_loss(d0_full, preds, gt, valid, cfg.max_disp)["total"]
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()
        opt.zero_grad()
        elapsed = time.perf_counter() - start
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # KiB on Linux
    print(f"{case} {elapsed:.3f} {rss:.1f}")


def parse(line_prefix: str, text: str) -> tuple[float, float]:
    for line in text.splitlines():
        parts = line.split()
        if len(parts) == 3 and parts[0] == line_prefix:
            return float(parts[1]), float(parts[2])
    raise RuntimeError(f"no '{line_prefix}' line in:\n{text}")


def main() -> int:
    if len(sys.argv) == 3 and sys.argv[1] == "--torch-case":
        torch_case(sys.argv[2])
        return 0
    env = dict(os.environ, RAYON_NUM_THREADS="2")
    subprocess.run(["cargo", "build", "--release", "--bench", "network"], cwd=ROOT, check=True, env=env)
    cases = sys.argv[1:] or ["infer", "train", "train4"]
    for case in cases:
        ours = subprocess.run(["cargo", "bench", "--bench", "network", "--", case], cwd=ROOT, env=env,
                              check=True, capture_output=True, text=True).stdout
        theirs = subprocess.run([sys.executable, __file__, "--torch-case", case], cwd=ROOT, env=env,
                                check=True, capture_output=True, text=True).stdout
        (ot, om), (tt, tm) = parse(case, ours), parse(case, theirs)
        print(f"{case}: ours {ot:.2f} s / {om:.0f} MiB   torch {tt:.2f} s / {tm:.0f} MiB   "
              f"time ratio {ot / tt:.2f}x   memory ratio {om / tm:.2f}x")
        print("\n".join(line for line in ours.splitlines() if line.startswith("  ")))
    return 0


if __name__ == "__main__":
    sys.exit(main())
