"""Times torch.matmul (2 threads) and our GEMM on the same f32 shapes in one run, and prints a
table of GFLOP/s and their ratio.

Run from the crate root:  .venv/bin/python benches/torch_matmul.py
Ours comes from `DMIO_GFLOPS=1 cargo bench --bench matmul` (see benches/matmul.rs), which prints
`<impl> <dtype> <m>x<k>x<n> <GFLOP/s>` lines. Torch is timed before and after it, and each side
keeps its best batch, so a burst of load from other processes hurts neither side more.
"""

import os
import subprocess
import time

import torch

SHAPES = [(256, 256, 256), (512, 512, 512), (128, 4096, 1152)]


def torch_gflops(m, k, n, batches=20, batch_seconds=0.03):
    """Best GFLOP/s of torch.matmul over `batches` timed batches, after a warm-up."""
    a, b = torch.rand(m, k) * 2 - 1, torch.rand(k, n) * 2 - 1
    start, reps = time.perf_counter(), 0
    while time.perf_counter() - start < batch_seconds:
        torch.matmul(a, b)
        reps += 1
    best = 0.0
    for _ in range(batches):
        t = time.perf_counter()
        for _ in range(reps):
            torch.matmul(a, b)
        best = max(best, 2 * m * k * n * reps / (time.perf_counter() - t) / 1e9)
    return best


def ours_gflops():
    """{(impl, dtype, 'mxkxn'): GFLOP/s} from the bench's plain-output mode."""
    env = dict(os.environ, DMIO_GFLOPS="1")
    out = subprocess.run(
        ["cargo", "bench", "--bench", "matmul"],
        env=env, capture_output=True, text=True, check=True,
        cwd=os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."),
    ).stdout
    result = {}
    for line in out.splitlines():
        parts = line.split()
        if len(parts) == 4:
            result[(parts[0], parts[1], parts[2])] = float(parts[3])
    return result


def main():
    torch.set_num_threads(2)
    before = {s: torch_gflops(*s) for s in SHAPES}
    ours = ours_gflops()
    after = {s: torch_gflops(*s) for s in SHAPES}
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads; GFLOP/s, f32")
    header = ["m x k x n", "ours", "torch", "ours/torch", "matrixmultiply", "faer", "ours f64"]
    print(" | ".join(f"{h:>14}" for h in header))
    for s in SHAPES:
        key = "x".join(map(str, s))
        t = max(before[s], after[s])
        o = ours[("ours", "f32", key)]
        row = [key, f"{o:.1f}", f"{t:.1f}", f"{o / t:.2f}",
               f"{ours[('matrixmultiply', 'f32', key)]:.1f}", f"{ours[('faer', 'f32', key)]:.1f}",
               f"{ours[('ours', 'f64', key)]:.1f}"]
        print(" | ".join(f"{c:>14}" for c in row))


if __name__ == "__main__":
    main()
