"""Where a disparity map of the bundled Aloe pair goes wrong: bad-2 split by the kind of pixel
(issue 8, item 3). Reads the PFM that `dmio eval --downscale K --out D.pfm` writes.

    .venv/bin/pip install numpy pillow     # once, into the git-ignored venv
    dmio eval --left assets/aloe/aloeL.jpg --right assets/aloe/aloeR.jpg \\
        --gt assets/aloe/aloeGT.png --downscale 4 --iters 8 --out runs/aloe4.pfm
    .venv/bin/python tests/reference/aloe_errors.py runs/aloe4.pfm [more.pfm ...] [--downscale 4]

The ground truth is dmio's reduction (each K x K block's centre pixel, divided by K, 0 =
unknown). Every GT-valid pixel falls in exactly one class, decided from the ground truth alone:

- out of view: its match `x - d` lies left of the right image;
- occluded: a nearer pixel to its right lands on or left of its match in the right image
  (`min over x2 > x of x2 - d(x2)` below `x - d - 0.5`);
- edge: the ground truth varies by more than 2 px within its 5 x 5 neighbourhood;
- flat: the rest, also split by the ground truth's disparity (Aloe's leaves are the near part).

Per class: its share of the pixels, its bad-2, the points of bad-2 it contributes, and its mean
signed error (prediction minus GT; negative means too far).
"""
import argparse
import pathlib
import warnings

import numpy as np
from PIL import Image

ALOE = pathlib.Path(__file__).resolve().parents[2] / "assets" / "aloe"


def read_pfm(path):
    with open(path, "rb") as f:
        if f.readline().strip() != b"Pf":
            raise SystemExit(f"{path}: not a one-channel PFM")
        width, height = map(int, f.readline().split())
        scale = float(f.readline())
        dtype = "<f4" if scale < 0 else ">f4"
        data = np.frombuffer(f.read(), dtype=dtype).reshape(height, width)
    return np.flipud(data).astype(np.float64)


def reduced_gt(k):
    gt = np.asarray(Image.open(ALOE / "aloeGT.png"), dtype=np.float64)
    h, w = gt.shape[0] // k, gt.shape[1] // k
    return gt[k // 2 :: k, k // 2 :: k][:h, :w] / k


def classes(gt):
    """Boolean masks (out of view, occluded, edge, flat) over the GT-valid pixels."""
    valid = gt > 0
    h, w = gt.shape
    xs = np.arange(w, dtype=np.float64)[None, :]
    match = np.where(valid, xs - gt, np.inf)
    # Suffix minimum over the pixels strictly to the right of each pixel.
    right_min = np.minimum.accumulate(match[:, ::-1], axis=1)[:, ::-1]
    right_min = np.concatenate([right_min[:, 1:], np.full((h, 1), np.inf)], axis=1)
    out_of_view = valid & (xs - gt < 0)
    occluded = valid & ~out_of_view & (right_min < xs - gt - 0.5)
    padded = np.pad(np.where(valid, gt, np.nan), 2, mode="edge")
    windows = np.lib.stride_tricks.sliding_window_view(padded, (5, 5))
    with warnings.catch_warnings():  # windows without a valid pixel: NaN, never an edge
        warnings.simplefilter("ignore", RuntimeWarning)
        spread = np.nanmax(windows, axis=(2, 3)) - np.nanmin(windows, axis=(2, 3))
    edge = valid & ~out_of_view & ~occluded & (spread > 2)
    flat = valid & ~out_of_view & ~occluded & ~edge
    return valid, {"out of view": out_of_view, "occluded": occluded, "edge": edge, "flat": flat}


def report(path, gt, valid, masks):
    pred = read_pfm(path)
    if pred.shape != gt.shape:
        raise SystemExit(f"{path}: {pred.shape} is not the reduced GT's {gt.shape}")
    err = pred - gt
    bad = valid & (np.abs(err) > 2)
    n = valid.sum()
    print(f"{path}: bad-2 {100 * bad.sum() / n:.2f} % of {n} GT-valid pixels")
    rows = list(masks.items())
    for lo, hi in [(0, 20), (20, 30), (30, 40), (40, 1e9)]:
        band = masks["flat"] & (gt >= lo) & (gt < hi)
        rows.append((f"flat, GT {lo}-{hi:g} px" if hi < 1e9 else f"flat, GT {lo}+ px", band))
    print(f"  {'class':<20} {'share %':>8} {'bad-2 %':>8} {'points':>7} {'mean err':>9}")
    for name, mask in rows:
        count = mask.sum()
        if count == 0:
            continue
        print(
            f"  {name:<20} {100 * count / n:8.1f} {100 * (bad & mask).sum() / count:8.1f}"
            f" {100 * (bad & mask).sum() / n:7.2f} {err[mask].mean():+9.2f}"
        )


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("pfm", nargs="+")
    parser.add_argument("--downscale", type=int, default=4)
    args = parser.parse_args()
    gt = reduced_gt(args.downscale)
    valid, masks = classes(gt)
    for path in args.pfm:
        report(path, gt, valid, masks)


if __name__ == "__main__":
    main()
