#!/usr/bin/env python3
"""Times the layers of benches/conv.rs in PyTorch (2 threads) and in dmio, in the same run.

Runs `cargo bench --bench conv` with DMIO_CONV_MS=1 (which prints `<case> <ms>` lines), then
times forward + backward (gradients of input, weight and bias) of the same f32 layers in torch,
and prints case / ours ms / torch ms / ratio. Both sides take the median of 15 timed runs after
one warm-up, in each of 3 rounds, and the median over the rounds is printed. Usage, from the repository root:

    CARGO_TARGET_DIR=/work/target-conv .venv/bin/python benches/torch_conv.py
"""

from __future__ import annotations

import os
import statistics
import subprocess
import time
from pathlib import Path

import torch
import torch.nn.functional as F

ROOT = Path(__file__).resolve().parents[1]
# Timed runs per case on each side (the medians are compared); as in benches/conv.rs.
TIMED_RUNS = 15
ROUNDS = 3

# name -> (input shape, weight shape, op); must match `cases()` in benches/conv.rs.
CASES = {
    "conv2d_128_3x3_1x128x64x128": ((1, 128, 64, 128), (128, 128, 3, 3), F.conv2d),
    "conv3d_16_3x3x3_1x16x48x64x128": ((1, 16, 48, 64, 128), (16, 16, 3, 3, 3), F.conv3d),
}


def ours() -> dict[str, float]:
    env = dict(os.environ, DMIO_CONV_MS="1")
    out = subprocess.run(
        ["cargo", "bench", "--bench", "conv"], cwd=ROOT, env=env, check=True, capture_output=True, text=True
    ).stdout
    times = {}
    for line in out.splitlines():
        parts = line.split()
        if len(parts) == 2 and parts[0] in CASES:
            times[parts[0]] = float(parts[1])
    return times


def torch_ms(x_shape, w_shape, op) -> float:
    gen = torch.Generator().manual_seed(3)
    x = torch.randn(x_shape, generator=gen).requires_grad_(True)
    w = torch.randn(w_shape, generator=gen).requires_grad_(True)
    b = torch.randn(w_shape[0], generator=gen).requires_grad_(True)
    # The upstream gradient is made once, outside the timed runs (as benches/conv.rs does).
    upstream = torch.full_like(op(x, w, b, padding=1), 1e-3)

    def run():
        y = op(x, w, b, padding=1)
        y.backward(upstream)
        return y

    run()
    times = []
    for _ in range(TIMED_RUNS):
        # The last run's gradients and output are freed outside the timed region (as
        # benches/conv.rs frees what a run made after its clock stops).
        for t in (x, w, b):
            t.grad = None
        start = time.perf_counter()
        y = run()
        times.append((time.perf_counter() - start) * 1e3)
        del y
    return statistics.median(times)


def main() -> None:
    torch.set_num_threads(2)
    # Whole rounds (a fresh `cargo bench` process, then torch) repeated, medians over the rounds:
    # on this machine one process can run 30 % slower than the next for the same work.
    mine: dict[str, list[float]] = {name: [] for name in CASES}
    theirs: dict[str, list[float]] = {name: [] for name in CASES}
    for _ in range(ROUNDS):
        for name, ms in ours().items():
            mine[name].append(ms)
        for name, (xs, ws, op) in CASES.items():
            theirs[name].append(torch_ms(xs, ws, op))
    print(f"{'case':<34} {'ours ms':>9} {'torch ms':>9} {'ratio':>6}")
    for name in CASES:
        a = statistics.median(mine[name]) if mine[name] else float("nan")
        b = statistics.median(theirs[name])
        print(f"{name:<34} {a:>9.1f} {b:>9.1f} {a / b:>6.2f}")
    print(
        f"(torch {torch.__version__}, {torch.get_num_threads()} threads; medians of {ROUNDS} rounds; "
        "ratio = ours / torch)"
    )


if __name__ == "__main__":
    main()
