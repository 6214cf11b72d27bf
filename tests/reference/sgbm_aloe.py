"""OpenCV StereoSGBM on the bundled Aloe pair at full, half and quarter size: the classical
reference beside dmio's table in the README (issue 8, item 3).

    .venv/bin/pip install opencv-python-headless    # once, into the git-ignored venv
    .venv/bin/python tests/reference/sgbm_aloe.py

The reduction is dmio's `--downscale K`: images by the mean of each K x K block (rounded to 8 bit,
as SGBM reads 8-bit images), the ground truth at each block's centre pixel (K*y + K/2,
K*x + K/2), divided by K, 0 = unknown. Settings as in shared/data/aloe/README.md (block 5,
256 disparities at full size, HH mode) with OpenCV's sample values for the rest; a pixel SGBM
leaves without a disparity counts as an error, as in that README.
"""
import json
import pathlib

import cv2
import numpy as np

ALOE = pathlib.Path(__file__).resolve().parents[2] / "assets" / "aloe"


def box_downscale(img, k):
    h, w = img.shape[0] // k, img.shape[1] // k
    blocks = img[: h * k, : w * k].astype(np.float64).reshape(h, k, w, k, -1)
    return blocks.mean(axis=(1, 3))


def sgbm(left, right, max_disp):
    block = 5
    matcher = cv2.StereoSGBM_create(
        minDisparity=0,
        numDisparities=max_disp,
        blockSize=block,
        P1=8 * 3 * block * block,
        P2=32 * 3 * block * block,
        disp12MaxDiff=1,
        uniquenessRatio=10,
        speckleWindowSize=100,
        speckleRange=32,
        mode=cv2.STEREO_SGBM_MODE_HH,
    )
    return matcher.compute(left, right).astype(np.float64) / 16.0


def main():
    left = cv2.imread(str(ALOE / "aloeL.jpg"))
    right = cv2.imread(str(ALOE / "aloeR.jpg"))
    gt = cv2.imread(str(ALOE / "aloeGT.png"), cv2.IMREAD_GRAYSCALE).astype(np.float64)
    rows = []
    for k in (1, 2, 4):
        l = np.rint(box_downscale(left, k)).astype(np.uint8)
        r = np.rint(box_downscale(right, k)).astype(np.uint8)
        g = gt[k // 2 :: k, k // 2 :: k][: l.shape[0], : l.shape[1]] / k
        max_disp = max(16, -(-256 // k // 16) * 16)
        d = sgbm(l, r, max_disp)
        valid = g > 0
        predicted = d >= 0
        err = np.where(predicted, np.abs(d - g), np.inf)[valid]
        row = {
            "downscale": k,
            "size": [int(l.shape[1]), int(l.shape[0])],
            "num_disparities": max_disp,
            "no_prediction_pct": 100.0 * float(np.mean(~predicted[valid])),
            "epe_predicted": float(np.mean(err[np.isfinite(err)])),
        }
        for t in (1, 2, 3):
            row[f"bad{t}"] = 100.0 * float(np.mean(err > t))
            row[f"bad{t}_predicted"] = 100.0 * float(np.mean(err[np.isfinite(err)] > t))
        rows.append(row)
        print(json.dumps(row))
    print(f"opencv {cv2.__version__}")


if __name__ == "__main__":
    main()
