#!/usr/bin/env python3
"""`dmio infer` against the PyTorch mirror at the Aloe sizes (issue 6, item 6): the `dmio` preset,
2 threads each, one process per case, wall time and peak resident memory, with the ratios.

Cases:
  half8    half-size Aloe, 641 x 555 (padded to 672 x 576), N = 8
  half32   the same, N = 32
  full8    full-size Aloe, 1282 x 1110 (padded to 1312 x 1120), N = 8

Weights: the mirror's `dmio` preset with the fixture-weight formula (tests/reference/mirror/
weights.py, splitmix64 by name and index), saved as a bare state_dict (safetensors, no config),
so ours runs it with `--preset dmio` exactly as it would a converted IGEV checkpoint.

Inputs: the same pixels on both sides. The venv has no JPEG decoder (no PIL / torchvision), so the
pairs are not the Aloe photographs but seeded uniform noise of Aloe's sizes in [0, 255] (as
benches/torch_network.py uses); the network has no data-dependent control flow, so its time and
memory do not depend on the pixel values. Ours reads them as 8-bit RGB PNGs written here (zlib);
the mirror gets the same arrays as tensors. The two predictions are compared as a sanity check.

Measured per case (each in its own process, the parent takes the child's rusage with wait4):
  ours   wall time of the whole `dmio infer` process, its "network" seconds (from the summary line
         it prints: inference alone, without decoding and loading), peak RSS
  torch  wall time of the process, the seconds of `model.infer` alone, peak RSS
and the ratios ours / torch of the network seconds and of the peak RSS (goal: <= 1.0x each).

Run from the repository root (takes several minutes; not part of the test suite):
  .venv/bin/python benches/aloe_infer.py               # all cases
  .venv/bin/python benches/aloe_infer.py half8 full8   # a subset
"""

from __future__ import annotations

import os
import struct
import subprocess
import sys
import tempfile
import time
import zlib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BINARY = Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target")) / "release" / "dmio"
THREADS = "2"
SIZES = {"half": (555, 641), "full": (1110, 1282)}  # (H, W)
CASES = {"half8": ("half", 8), "half32": ("half", 32), "full8": ("full", 8)}
SEED = 2024


def pair(size: str):
    """The seeded uniform [0, 255] integer pair of `size`: two uint8 arrays [H, W, 3]."""
    import numpy as np

    h, w = SIZES[size]
    rng = np.random.default_rng(SEED)
    return (rng.integers(0, 256, (h, w, 3), dtype=np.uint8),
            rng.integers(0, 256, (h, w, 3), dtype=np.uint8))


def write_png(path: Path, rgb) -> None:
    """An 8-bit RGB PNG (filter 0 on every row)."""
    h, w, _ = rgb.shape
    raw = b"".join(b"\x00" + rgb[y].tobytes() for y in range(h))

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    ihdr = struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(raw, 6))
                     + chunk(b"IEND", b""))


def read_pfm(path: Path):
    """A `Pf` little-endian PFM as a float32 array [H, W], top row first."""
    import numpy as np

    data = path.read_bytes()
    header, pos = [], 0
    while len(header) < 4:  # magic, width, height, scale
        while data[pos:pos + 1].isspace():
            pos += 1
        start = pos
        while not data[pos:pos + 1].isspace():
            pos += 1
        header.append(data[start:pos].decode())
    pos += 1
    assert header[0] == "Pf" and float(header[3]) < 0, header
    w, h = int(header[1]), int(header[2])
    return np.frombuffer(data[pos:], dtype="<f4").reshape(h, w)[::-1]


def mirror_modules():
    sys.path.insert(0, str(ROOT / "tests" / "reference"))
    import torch

    from mirror import weights
    from mirror.config import Config
    from mirror.network import DMIO

    return torch, weights, Config, DMIO


def make_weights(path: str) -> None:
    """Child process: the `dmio` preset with the formula weights, saved as a bare state_dict."""
    torch, weights, Config, DMIO = mirror_modules()
    from safetensors.torch import save_file

    model = DMIO(Config.preset_named("dmio"))
    with torch.no_grad():
        weights.formula_init(model)
    # clone(): `norm3` and `downsample.1` share storage, which save_file refuses.
    state = {k: v.detach().clone().contiguous() for k, v in model.state_dict().items()}
    save_file(state, path)


def torch_case(size: str, iters: int, weights_path: str, out_path: str) -> None:
    """Child process: the mirror's inference on the case's pair; prints `torch <seconds>`."""
    torch, _, Config, DMIO = mirror_modules()
    import numpy as np
    from safetensors.torch import load_file

    torch.set_num_threads(int(THREADS))
    model = DMIO(Config.preset_named("dmio"))
    model.load_state_dict(load_file(weights_path), strict=True)
    model.eval()
    left, right = (torch.from_numpy(a.astype(np.float32)).permute(2, 0, 1)[None].contiguous()
                   for a in pair(size))
    start = time.perf_counter()
    with torch.no_grad():
        out = model.infer(left, right, iters=iters)
    elapsed = time.perf_counter() - start
    np.save(out_path, out[0, 0].numpy())
    print(f"torch {elapsed:.3f}")


def run_child(cmd: list[str], env: dict) -> tuple[float, float, str, str]:
    """Runs `cmd` as a child with stdout/stderr to temporary files; returns (wall seconds, peak RSS
    MiB of that child alone, stdout, stderr)."""
    with tempfile.TemporaryFile("w+") as out, tempfile.TemporaryFile("w+") as err:
        start = time.perf_counter()
        proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=out, stderr=err, text=True)
        _, status, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - start
        proc.returncode = os.waitstatus_to_exitcode(status)
        out.seek(0)
        err.seek(0)
        stdout, stderr = out.read(), err.read()
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed ({proc.returncode}):\n{stdout}\n{stderr}")
    return wall, usage.ru_maxrss / 1024.0, stdout, stderr  # ru_maxrss is KiB on Linux


def network_seconds(stderr: str) -> float:
    """The `(network X s)` of our summary line `dmio infer: T s (network X s), peak memory M MiB`."""
    for line in stderr.splitlines():
        if line.startswith("dmio infer:") and "(network " in line:
            return float(line.split("(network ")[1].split(" s)")[0])
    raise RuntimeError(f"no summary line in:\n{stderr}")


def main(argv: list[str]) -> int:
    if argv[:1] == ["--make-weights"]:
        make_weights(argv[1])
        return 0
    if argv[:1] == ["--torch-case"]:
        torch_case(argv[1], int(argv[2]), argv[3], argv[4])
        return 0
    cases = argv or list(CASES)
    unknown = [c for c in cases if c not in CASES]
    if unknown:
        print(f"unknown case(s) {unknown}; cases: {', '.join(CASES)}", file=sys.stderr)
        return 2
    env = dict(os.environ, RAYON_NUM_THREADS=THREADS, OMP_NUM_THREADS=THREADS,
               MKL_NUM_THREADS=THREADS)
    subprocess.run(["cargo", "build", "--release", "--bin", "dmio"], cwd=ROOT, env=env, check=True)
    import numpy as np

    with tempfile.TemporaryDirectory(prefix="dmio-aloe-bench-") as tmp:
        tmp = Path(tmp)
        weights_path = tmp / "dmio_formula.safetensors"
        run_child([sys.executable, __file__, "--make-weights", str(weights_path)], env)
        for size in sorted({CASES[c][0] for c in cases}):
            left, right = pair(size)
            write_png(tmp / f"{size}_left.png", left)
            write_png(tmp / f"{size}_right.png", right)
        rows = []
        for case in cases:
            size, iters = CASES[case]
            ours_pfm, torch_npy = tmp / f"{case}.pfm", tmp / f"{case}.npy"
            ours_wall, ours_rss, _, ours_err = run_child(
                [str(BINARY), "infer", "--left", str(tmp / f"{size}_left.png"),
                 "--right", str(tmp / f"{size}_right.png"), "--weights", str(weights_path),
                 "--preset", "dmio", "--iters", str(iters), "--downscale", "1", "--upscale", "1",
                 "--out", str(ours_pfm), "--quiet"], env)
            ours_net = network_seconds(ours_err)
            torch_wall, torch_rss, torch_out, _ = run_child(
                [sys.executable, __file__, "--torch-case", size, str(iters), str(weights_path),
                 str(torch_npy)], env)
            torch_net = float(torch_out.split()[-1])
            diff = float(np.abs(read_pfm(ours_pfm) - np.load(torch_npy)).max())
            rows.append((case, ours_wall, ours_net, ours_rss, torch_wall, torch_net, torch_rss, diff))
            print(f"{case}: ours {ours_net:.2f} s network ({ours_wall:.2f} s wall), {ours_rss:.0f} MiB; "
                  f"torch {torch_net:.2f} s infer ({torch_wall:.2f} s wall), {torch_rss:.0f} MiB; "
                  f"time ratio {ours_net / torch_net:.2f}x, memory ratio {ours_rss / torch_rss:.2f}x; "
                  f"max |ours - torch| {diff:.2e} px", flush=True)
    print()
    print(f"{'case':<8} {'ours s':>8} {'torch s':>8} {'time x':>7} {'ours MiB':>9} {'torch MiB':>10} "
          f"{'mem x':>6} {'max diff px':>12}")
    for case, _, on, orss, _, tn, trss, diff in rows:
        print(f"{case:<8} {on:>8.2f} {tn:>8.2f} {on / tn:>7.2f} {orss:>9.0f} {trss:>10.0f} "
              f"{orss / trss:>6.2f} {diff:>12.2e}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
