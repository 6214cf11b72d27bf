"""Torch mirrors of the norm_pool op cases, `src/check/cases/norm_pool.rs`, in the same order.

`make_fixtures.py` imports `CASES`. Run as a script, this module also writes the BatchNorm
running-statistics fixture, which the generic fixture format cannot hold (it stores only outputs
and gradients):

    .venv/bin/python tests/reference/norm_pool_cases.py

writes ``tests/fixtures/norm/batchnorm_running.safetensors`` (deterministic bytes) with, for each
dtype prefix ``f32``/``f64`` and each case ``bn2d`` ``[4, 3, 5, 6]`` and ``bn3d`` ``[2, 3, 3, 4, 5]``:

    <dtype>.<case>.x                               the input
    <dtype>.<case>.running_mean0 / running_var0    the running statistics before the step
    <dtype>.<case>.out                             F.batch_norm(training=True) output (no affine)
    <dtype>.<case>.running_mean / running_var      the running statistics after the step

(momentum 0.1, eps 1e-5; the update uses the unbiased batch variance). Inputs are drawn from a
``torch.Generator`` seeded with ``zlib.crc32("batchnorm_running")``.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from fixture_lib import DTYPES, REPO_ROOT, Case, any_, case, configure_torch, seed_of, serialize

EPS = 1e-5
MOMENTUM = 0.1

# The fixed running statistics of `batch_norm2d_eval` (`eval_running_stats` in the Rust file).
EVAL_MEAN = [0.25, -0.5, 0.125]
EVAL_VAR = [0.5, 1.5, 2.25]


def per_channel(v: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """A `[C]` tensor shaped to broadcast over `x [B, C, ...]`."""
    return v.reshape((1, -1) + (1,) * (x.dim() - 2))


def batch_norm_train(x: torch.Tensor, w: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Training-mode BatchNorm with fresh running statistics (0 / 1), as the Rust case does."""
    c = x.shape[1]
    running_mean = torch.zeros(c, dtype=x.dtype)
    running_var = torch.ones(c, dtype=x.dtype)
    return F.batch_norm(x, running_mean, running_var, w, b, training=True, momentum=MOMENTUM, eps=EPS)


def batch_norm_eval(x: torch.Tensor, w: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    mean = torch.tensor(EVAL_MEAN, dtype=x.dtype)
    var = torch.tensor(EVAL_VAR, dtype=x.dtype)
    return F.batch_norm(x, mean, var, w, b, training=False, eps=EPS)


def layer_norm_with_bias(x: torch.Tensor, w: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Restormer `WithBias_LayerNorm` over the channel axis of NCHW, written out by hand."""
    mu = x.mean(1, keepdim=True)
    sigma = x.var(1, keepdim=True, unbiased=False)
    return (x - mu) / torch.sqrt(sigma + EPS) * per_channel(w, x) + per_channel(b, x)


def layer_norm_bias_free(x: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    """Restormer `BiasFree_LayerNorm`: x is divided by the std but NOT centred."""
    sigma = x.var(1, keepdim=True, unbiased=False)
    return x / torch.sqrt(sigma + EPS) * per_channel(w, x)


CASES: list[Case] = [
    # Normalisation.
    case("batch_norm2d_train", [any_(2, 3, 4, 5), any_(3), any_(3)], batch_norm_train),
    case("batch_norm3d_train", [any_(2, 3, 2, 3, 4), any_(3), any_(3)], batch_norm_train),
    case("batch_norm2d_eval", [any_(2, 3, 4, 5), any_(3), any_(3)], batch_norm_eval),
    case("instance_norm2d", [any_(2, 3, 4, 5)], lambda x: F.instance_norm(x, eps=EPS)),
    case(
        "instance_norm2d_affine",
        [any_(2, 3, 4, 5), any_(3), any_(3)],
        lambda x, w, b: F.instance_norm(x, weight=w, bias=b, eps=EPS),
    ),
    case("layer_norm_with_bias", [any_(2, 4, 3, 5), any_(4), any_(4)], layer_norm_with_bias),
    case("layer_norm_bias_free", [any_(2, 4, 3, 5), any_(4)], layer_norm_bias_free),
    # Pooling.
    case("avg_pool2d_3x3_s2_p1", [any_(2, 3, 7, 6)], lambda x: F.avg_pool2d(x, 3, 2, 1)),
    case("avg_pool2d_1x2", [any_(2, 3, 4, 7)], lambda x: F.avg_pool2d(x, (1, 2), (1, 2))),
    case("avg_pool3d_2x2x2", [any_(1, 2, 4, 5, 6)], lambda x: F.avg_pool3d(x, 2, 2)),
    case("max_pool2d_2x2_s2", [any_(2, 3, 6, 7)], lambda x: F.max_pool2d(x, 2, 2)),
    case("max_pool2d_3x3_s2_p1", [any_(2, 3, 7, 6)], lambda x: F.max_pool2d(x, 3, 2, 1)),
    case("adaptive_avg_pool2d", [any_(2, 2, 7, 10)], lambda x: F.adaptive_avg_pool2d(x, (3, 4))),
]

RUNNING_PATH = REPO_ROOT / "tests" / "fixtures" / "norm" / "batchnorm_running.safetensors"
RUNNING_SHAPES = {"bn2d": (4, 3, 5, 6), "bn3d": (2, 3, 3, 4, 5)}


def running_stats_tensors() -> dict[str, torch.Tensor]:
    """One training step of BatchNorm per shape and dtype, with the statistics before and after."""
    gen = torch.Generator().manual_seed(seed_of("batchnorm_running"))
    tensors: dict[str, torch.Tensor] = {}
    for name, shape in RUNNING_SHAPES.items():
        c = shape[1]
        x64 = torch.rand(shape, generator=gen, dtype=torch.float64) * 4.0 - 2.0
        mean64 = torch.rand(c, generator=gen, dtype=torch.float64) * 2.0 - 1.0
        var64 = 0.5 + torch.rand(c, generator=gen, dtype=torch.float64) * 1.5
        for prefix, dtype in DTYPES.items():
            x, mean, var = x64.to(dtype), mean64.to(dtype), var64.to(dtype)
            key = f"{prefix}.{name}"
            tensors[f"{key}.x"] = x
            tensors[f"{key}.running_mean0"] = mean.clone()
            tensors[f"{key}.running_var0"] = var.clone()
            tensors[f"{key}.out"] = F.batch_norm(x, mean, var, training=True, momentum=MOMENTUM, eps=EPS)
            tensors[f"{key}.running_mean"] = mean
            tensors[f"{key}.running_var"] = var
    return tensors


def write_running_fixture() -> None:
    metadata = {
        "torch_version": torch.__version__,
        "generator": "tests/reference/norm_pool_cases.py",
        "momentum": str(MOMENTUM),
        "eps": str(EPS),
    }
    RUNNING_PATH.parent.mkdir(parents=True, exist_ok=True)
    RUNNING_PATH.write_bytes(serialize(running_stats_tensors(), metadata))
    print(f"wrote {RUNNING_PATH.relative_to(REPO_ROOT)}")


if __name__ == "__main__":
    configure_torch()
    write_running_fixture()
