#!/usr/bin/env python3
"""Network fixtures of the PyTorch mirror (see README.md in this folder for every key).

Writes
    tests/fixtures/mirror/tiny.safetensors       the `tiny` preset (DMIO graph): every intermediate,
                                                 losses, all gradients, inference (weights: the
                                                 splitmix64 formula of weights.py, not stored)
    tests/fixtures/mirror/igev_tiny.safetensors  the igev switches at the tiny widths: outputs,
                                                 losses, the gradients of every ≤1-axis parameter
and checks the parameter counts of the full-size presets (spec §20.1, §20.6) first.

Usage (from the repository root):

    .venv/bin/python tests/reference/mirror/make_mirror_fixtures.py           # (re)write
    .venv/bin/python tests/reference/mirror/make_mirror_fixtures.py --check   # exit 1 if stale
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import sys
from pathlib import Path

sys.path[0] = str(Path(__file__).resolve().parents[1])  # tests/reference, not this folder

import torch  # noqa: E402
from torch import nn  # noqa: E402

import mirror  # noqa: E402,F401  (puts tests/reference on sys.path)
from fixture_lib import REPO_ROOT, serialize  # noqa: E402
from layer_lib import randomize  # noqa: E402
from mirror import weights  # noqa: E402
from mirror.bridge import beta, sequence_weights, training_times  # noqa: E402
from mirror.config import Config  # noqa: E402
from mirror.geometry import GeometryVolume  # noqa: E402
from mirror.loss import total_loss  # noqa: E402
from mirror.network import DMIO, init_weights  # noqa: E402
from mirror.upsample import context_upsample  # noqa: E402

OUT_DIR = REPO_ROOT / "tests" / "fixtures" / "mirror"
GENERATOR = "tests/reference/mirror/make_mirror_fixtures.py"
SEED = 20240605
BATCH, HEIGHT, WIDTH = 2, 64, 128
TRAIN_ITERS = 3
PAD_CROP = (0, 3, 5, 57, 113)
VERIFY_ITERS = 3  # iterations of the dmio-verify reference (eval mode, on the padding input)  # sample, top, left, height, width of the padding test input


def count(model: nn.Module, prefix: str = "") -> int:
    return sum(p.numel() for n, p in model.named_parameters() if n.startswith(prefix))


# --------------------------------------------------------------------------------------------
# Self-checks
# --------------------------------------------------------------------------------------------


def check_counts() -> dict[str, int]:
    torch.manual_seed(0)
    igev, dmio, tiny = (DMIO(Config.preset_named(n)) for n in ("igev", "dmio", "tiny"))
    got = count(igev)
    assert got == 12_598_114, f"igev parameter count {got} != 12,598,114 (spec §20.1)"
    parts = {"feature.": 2_116_544, "cnet.": 4_321_184, "update_block.": 4_108_384, "cost_agg.": 432_832}
    for prefix, want in parts.items():
        assert count(igev, prefix) == want, (prefix, count(igev, prefix), want)
    assert count(igev, "context_zqr_convs.") == 1_328_256
    added = count(dmio) - got
    assert added == 442_772, f"dmio additions {added} != 442,772 (spec §20.6)"
    assert count(dmio, "context_att.") == 3 * 69_252
    assert count(dmio, "update_block.time_encoder.") == 131_712
    assert count(dmio, "update_block.encoder.time_proj") == 16_512
    assert count(dmio, "update_block.agent_att.") == 86_792
    # Every IGEV key (and shape) is a DMIO key: warm start by name.
    dsd = dmio.state_dict()
    for k, v in igev.state_dict().items():
        assert k in dsd and dsd[k].shape == v.shape, k
    # Spot checks of §20 shapes.
    sd = igev.state_dict()
    for k, shape in {"feature.block3.1.0.conv_pw.weight": (384, 64, 1, 1), "spx_2_gru.conv1.conv.weight": (32, 32, 4, 4),
                     "cost_agg.conv3_up.conv.weight": (48, 32, 4, 4, 4), "update_block.encoder.conv.weight": (127, 128, 3, 3),
                     "cnet.layer2.0.norm3.running_var": (96,), "cnet.layer2.0.downsample.1.running_var": (96,),
                     "context_zqr_convs.2.weight": (384, 128, 3, 3), "update_block.gru16.convz.weight": (128, 256, 3, 3)}.items():
        assert tuple(sd[k].shape) == shape, (k, sd[k].shape)
    counts = {"igev": got, "dmio": count(dmio), "tiny": count(tiny), "igev_tiny": count(DMIO(Config.igev_tiny()))}
    print(f"parameters: igev {counts['igev']:,}  dmio {counts['dmio']:,} (+{added:,})  tiny {counts['tiny']:,}  "
          f"igev_tiny {counts['igev_tiny']:,}")
    return counts


def check_config() -> None:
    """The JSON form is Rust's (src/dmio/config_json.rs); every preset round-trips."""
    want = {"agent_attention": True, "bridge": "linear", "channel_attention": True, "ffn": False, "hide_free": False,
            "infer_iters": 8, "max_disp": 96, "preset": "tiny", "reproject": False,
            "schedule": {"end": 3.0, "kind": "sigmoid", "start": -3.0, "tau": 1.1}, "smish": True,
            "time_encoder": True, "train_iters": 8, "training": "teacher_forced", "update": "bridge",
            "widths": {"agent_grid": 7, "context": [32, 48, 64], "groups": 8, "head": 64, "heads": 4, "mask": 16,
                       "mobilenet_multiplier": 0.5, "motion": 32, "spx4": 16, "stem": [16, 16], "time_hidden": 256}}
    assert Config.tiny().to_json() == json.dumps(want, sort_keys=True, separators=(",", ":"))
    for cfg in (Config.igev(), Config.dmio(), Config.tiny(), Config.igev_tiny()):
        assert Config.from_json(cfg.to_json()) == cfg, cfg.preset
    for text, field in ((Config.tiny().to_json().replace('"ffn":false,', ""), "'ffn'"),
                        (Config.tiny().to_json().replace('"linear"', '"sqrt"'), "'bridge'"),
                        (Config.tiny().to_json().replace('"mask":16', '"mask":16,"x":1'), "'widths.x'")):
        try:
            Config.from_json(text)
            raise AssertionError(f"accepted a bad config ({field})")
        except ValueError as e:
            assert field in str(e), e


def check_units() -> None:
    """Weight-independent checks of spec §21 (i)–(iii) and the schedules."""
    g = torch.Generator().manual_seed(1)
    b, c, h, w, m = 1, 6, 2, 12, 3
    fr = torch.randn(b, c, h, w, generator=g, dtype=torch.float64)
    fl = torch.zeros_like(fr)
    fl[..., m:] = fr[..., :-m]
    vol = GeometryVolume(torch.zeros(b, 2, 8, h, w, dtype=torch.float64), fl, fr)
    look = vol.lookup(torch.full((b, 1, h, w), float(m), dtype=torch.float64))
    sq = (fl ** 2).sum(1)
    tap0 = 2 * 9 + 4  # level-0 correlation, i = 0
    assert torch.allclose(look[:, tap0, :, m:], sq[..., m:])
    look = vol.lookup(torch.full((b, 1, h, w), m + 0.25, dtype=torch.float64))
    a0 = torch.einsum("bcyx,bcyz->byxz", fl, fr)
    x = torch.arange(m + 1, w)
    want = 0.75 * a0[0, :, x, x - m] + 0.25 * a0[0, :, x, x - m - 1]
    assert torch.allclose(look[0, tap0, :, m + 1:], want)
    # The lookup equals IGEV's route: grid_sample (bilinear, zeros, align_corners) on height-1 images.
    cost = torch.randn(2, 3, 10, h, w, generator=g, dtype=torch.float64)
    disp = torch.rand(2, 1, h, w, generator=g, dtype=torch.float64) * 14 - 2
    fl2, fr2 = (torch.randn(2, c, h, w, generator=g, dtype=torch.float64) for _ in range(2))
    ours = GeometryVolume(cost, fl2, fr2).lookup(disp)
    ref = []
    geo = cost.permute(0, 3, 4, 1, 2).reshape(2 * h * w, 3, 1, 10)
    corr = torch.einsum("bcyx,bcyz->byxz", fl2, fr2).reshape(2 * h * w, 1, 1, w)
    xs = torch.arange(w, dtype=torch.float64).reshape(1, 1, w, 1).expand(2, h, w, 1).reshape(-1, 1, 1, 1)
    dx = torch.arange(-4, 5, dtype=torch.float64).reshape(1, 1, 9, 1)
    for lvl in range(2):
        for vol, centre in ((geo, disp.reshape(-1, 1, 1, 1) / 2 ** lvl),
                            (corr, xs / 2 ** lvl - disp.reshape(-1, 1, 1, 1) / 2 ** lvl)):
            length = vol.shape[-1]
            px = centre + dx
            grid = torch.cat([2 * px / (length - 1) - 1, torch.zeros_like(px)], dim=-1)
            ref.append(torch.nn.functional.grid_sample(vol, grid, align_corners=True).reshape(2, h, w, -1))
        geo = torch.nn.functional.avg_pool2d(geo, [1, 2], stride=[1, 2])
        corr = torch.nn.functional.avg_pool2d(corr, [1, 2], stride=[1, 2])
    ref = torch.cat(ref, dim=-1).permute(0, 3, 1, 2)
    assert ours.shape == (2, 2 * 9 * 4, h, w) and torch.allclose(ours, ref, atol=1e-12), (ours - ref).abs().max()
    up = context_upsample(torch.full((1, 1, 4, 5), 3.0, dtype=torch.float64),
                          torch.softmax(torch.randn(1, 9, 16, 20, generator=g, dtype=torch.float64), 1))
    assert torch.allclose(up[..., 4:-4, 4:-4], torch.full_like(up[..., 4:-4, 4:-4], 3.0))
    sig = {"kind": "sigmoid", "start": -3.0, "end": 3.0, "tau": 1.1}
    for t, want in ((0.0, 1.0), (0.1, 0.954388), (0.25, 0.837823), (0.5, 0.5), (0.9, 0.045612), (1.0, 1e-9)):
        assert abs(beta(sig, t) - want) < 1e-6, (t, beta(sig, t))
    assert abs(sequence_weights(22)[0] - 0.205891) < 1e-6


def check_warm_start() -> None:
    """Spec §21 (iv) at the tiny widths: DMIO with CA and SMISH off and the additions zero-initialised,
    loaded with IGEV weights, gives IGEV's first-iteration prediction."""
    gen = torch.Generator().manual_seed(7)
    igev = DMIO(Config.igev_tiny())
    randomize(igev, gen)
    cfg = Config.tiny()
    cfg.channel_attention = cfg.smish = False
    dmio = init_weights(DMIO(cfg), torch.Generator().manual_seed(8))
    missing, unexpected = dmio.load_state_dict(igev.state_dict(), strict=False)
    assert not unexpected and all(k.startswith("update_block.") and ("time" in k or "agent_att" in k) for k in missing)
    left, right, _, _ = make_inputs(torch.Generator().manual_seed(9))
    igev.eval(), dmio.eval()
    a, b = igev.infer(left[:1], right[:1], iters=1), dmio.infer(left[:1], right[:1], iters=1)
    assert torch.equal(a, b), (a - b).abs().max()


# --------------------------------------------------------------------------------------------
# Inputs
# --------------------------------------------------------------------------------------------


def make_inputs(gen: torch.Generator):
    """Smooth random textures with a real disparity shift: right = T(y, x), left = T(y, x − d(y, x))
    with ``d`` a slanted plane plus a bump (≈ 8–36 px at full resolution). Ground truth = d, with an
    invalid block (valid 0, gt 500) per sample and, in sample 1, a valid-flagged patch with gt ≥
    max_disp (100..) that the loss's ``|gt| < max_disp`` test and the bridge target must exclude."""
    f64 = torch.float64
    ys = torch.arange(HEIGHT, dtype=f64)[:, None].expand(HEIGHT, WIDTH)
    xs = torch.arange(WIDTH, dtype=f64)[None, :].expand(HEIGHT, WIDTH)
    lefts, rights, gts, valids = [], [], [], []
    for b in range(BATCH):
        r = torch.rand(8, generator=gen, dtype=f64)
        cy, cx = 16 + 32 * r[0], 32 + 64 * r[1]
        d = (8 + 14 * r[2]) + (6 + 6 * r[3]) * xs / WIDTH \
            + (4 + 8 * r[4]) * torch.exp(-((xs - cx) ** 2 + (ys - cy) ** 2) / (2 * 14.0 ** 2))
        k = 14
        freq = 0.04 + 0.5 * torch.rand(3, k, generator=gen, dtype=f64)
        ang = 2 * math.pi * torch.rand(3, k, generator=gen, dtype=f64)
        phase = 2 * math.pi * torch.rand(3, k, generator=gen, dtype=f64)
        amp = (0.5 + torch.rand(3, k, generator=gen, dtype=f64)) / math.sqrt(k) * 1.6

        def tex(y, x):
            wx = (freq * torch.cos(ang))[..., None, None]
            wy = (freq * torch.sin(ang))[..., None, None]
            s = (amp[..., None, None] * torch.sin(wx * x + wy * y + phase[..., None, None])).sum(1)
            return 127.5 + 120.0 * torch.tanh(s)

        rights.append(tex(ys, xs))
        lefts.append(tex(ys, xs - d))
        gt = d.clone()
        valid = torch.ones_like(gt)
        valid[20:28, 40:52] = 0.0
        gt[20:28, 40:52] = 500.0
        if b == 1:
            gt[44:52, 96:108] = 100.0 + xs[44:52, 96:108] - 96.0
        gts.append(gt[None])
        valids.append(valid[None])
    to32 = lambda ts: torch.stack(ts).to(torch.float32)  # noqa: E731
    return to32(lefts), to32(rights), to32(gts), to32(valids)


# --------------------------------------------------------------------------------------------
# Fixtures
# --------------------------------------------------------------------------------------------

DESCRIPTION_TINY = {
    "input.*": "left, right [B,3,H,W] in [0,255]; gt [B,1,H,W] full-res disparity; valid [B,1,H,W] 0/1; "
               "pad_left/pad_right: the padding-test pair",
    "weights": "not stored (metadata weights = splitmix64): every parameter and float buffer by its name and flat "
               "index j: u = (splitmix64((crc32(name) << 32) | j) >> 11) / 2^53, then the layer_lib.redraw "
               "range rule in f64 (classifier.weight x30), rounded to f32; see tests/reference/mirror/README.md",
    "times": "[N,B] bridge times t_k of the training forward (f32; use these values)",
    "train activations": "feat.x4/x8/x16/x32 (left decoded features, before the stem concat), stem_2x, stem_4x "
                         "(left), desc.left/right, gwc, geo_volume (C_G), d0 [B,1,h,w] (1/4 units), d0_full, "
                         "context.l (after CA+SMISH), hidden.l (tanh), gates.l.{z,r,q}, lookup.0, disp.k (1/4), "
                         "disp_full.k",
    "loss.*": "init, seq, ssim, total = init + seq + 0.5 ssim",
    "grad.*": "d loss.total / d parameter, every named parameter (zeros where unused)",
    "state_after.*": "3-D BatchNorm running_mean/var after the training forward",
    "infer.*": "eval mode (all BNs eval) with the formula weights: n1, n4 (N = 1, 4 on input.left/right), "
               "pad (N = 4 on input.pad_left/pad_right)",
}


def metadata(cfg: Config, desc: dict, extra: dict) -> dict[str, str]:
    meta = {"torch_version": torch.__version__, "generator": GENERATOR, "config": cfg.to_json(),
            "seed": str(SEED), "description": json.dumps(desc, sort_keys=True), "train_iters": str(TRAIN_ITERS),
            "weights": "splitmix64"}
    meta.update(extra)
    return meta


def bn3d_stats(model: nn.Module) -> dict[str, torch.Tensor]:
    out = {}
    for name, m in model.named_modules():
        if isinstance(m, nn.BatchNorm3d):
            out[f"{name}.running_mean"] = m.running_mean.detach().clone()
            out[f"{name}.running_var"] = m.running_var.detach().clone()
    return out


def run(cfg: Config, model: DMIO, inputs, times, grads: str):
    """Inference then training forward + backward; returns the tensors to store (without state)."""
    left, right, gt, valid, pl, pr = inputs
    t: dict[str, torch.Tensor] = {}
    model.eval()
    t["infer.n1"] = model.infer(left, right, iters=1)
    t["infer.n4"] = model.infer(left, right, iters=4)
    t["infer.pad"] = model.infer(pl, pr, iters=4)
    assert t["infer.pad"].shape == (1, 1, PAD_CROP[3], PAD_CROP[4])

    model.set_training_mode()
    rec: dict[str, torch.Tensor] = {}
    d0_full, preds = model.train_forward(left, right, gt, valid, times=times, iters=TRAIN_ITERS, record=rec)
    losses = total_loss(d0_full, preds, gt, valid, cfg.max_disp)
    model.zero_grad(set_to_none=True)
    losses["total"].backward()
    for k, v in rec.items():
        t[k] = v.detach()
    for k, v in losses.items():
        t[f"loss.{k}"] = v.detach()
    for name, p in model.named_parameters():
        if grads == "all" or p.dim() <= 1:
            t[f"grad.{name}"] = p.grad.detach().clone() if p.grad is not None else torch.zeros_like(p)
    for k, v in bn3d_stats(model).items():
        t[f"state_after.{k}"] = v
    print("  losses: " + "  ".join(f"{k} {v.item():.6f}" for k, v in losses.items()))
    print("  d0 range [%.3f, %.3f]  final EPE %.3f px" % (
        t["d0"].min().item(), t["d0"].max().item(),
        (preds[-1] - gt)[(valid > 0.5) & (gt < cfg.max_disp)].abs().mean().item()))
    return t


def float64_gradients(cfg: Config, state: dict, inputs, times) -> dict[str, torch.Tensor]:
    """The training step again in float64 from the same (f32-valued) weights, inputs and times:
    ``loss64.total``; ``grad64.<name>`` for every parameter with at most one axis; for the others
    ``gradproj64.<name>`` = Σ_j g_j·(2·u_j − 1) with ``u_j`` the weight formula's uniform for the
    name ``"proj." + name`` (a fixed random projection the Rust side recomputes) and
    ``gradabs64.<name>`` = Σ_j |g_j| (its scale). Float64 gradients are well conditioned where the
    f32 ones of this random instance are not (README, "Gradients")."""
    model = DMIO(cfg)
    model.load_state_dict(state)
    model.double()
    left, right, gt, valid = (x.double() for x in inputs[:4])
    model.set_training_mode()
    d0_full, preds = model.train_forward(left, right, gt, valid, times=times, iters=TRAIN_ITERS)
    losses = total_loss(d0_full, preds, gt, valid, cfg.max_disp)
    losses["total"].backward()
    t = {"loss64.total": losses["total"].detach()}
    for name, p in model.named_parameters():
        g = p.grad.detach().clone() if p.grad is not None else torch.zeros_like(p)
        if p.dim() <= 1:
            t[f"grad64.{name}"] = g
        else:
            r = torch.from_numpy(2.0 * weights.uniforms("proj." + name, g.numel()) - 1.0)
            t[f"gradproj64.{name}"] = (g.reshape(-1) * r).sum()
            t[f"gradabs64.{name}"] = g.abs().sum()
    print(f"  float64: total {losses['total'].item():.12f}")
    return t


def build() -> dict[str, tuple[bytes, int]]:
    gen = torch.Generator().manual_seed(SEED)
    left, right, gt, valid = make_inputs(gen)
    s, top, lft, hh, ww = PAD_CROP
    pl = left[s:s + 1, :, top:top + hh, lft:lft + ww].contiguous()
    pr = right[s:s + 1, :, top:top + hh, lft:lft + ww].contiguous()
    inputs = (left, right, gt, valid, pl, pr)
    stored_inputs = {"input.left": left, "input.right": right, "input.gt": gt, "input.valid": valid,
                     "input.pad_left": pl, "input.pad_right": pr}

    cfg = Config.tiny()
    torch.manual_seed(0)
    model = DMIO(cfg)
    weights.formula_init(model)  # classifier.weight x30: a sharper soft-argmin (logit std 0.05 -> 1.5)
    times = training_times(TRAIN_ITERS, BATCH, gen)
    tiny_state = copy.deepcopy(model.state_dict())

    print("tiny:")
    tensors = dict(stored_inputs)
    tensors["times"] = times
    tensors.update(run(cfg, model, inputs, times, "all"))
    tensors.update(float64_gradients(cfg, tiny_state, inputs, times))
    out = {"tiny": (serialize(tensors, metadata(cfg, DESCRIPTION_TINY, {"fixture": "tiny"})), count(model))}

    print("igev_tiny:")
    icfg = Config.igev_tiny()
    imodel = DMIO(icfg)
    weights.formula_init(imodel)
    for k, v in imodel.state_dict().items():  # the formula depends on the name only: tiny's values
        assert torch.equal(v, tiny_state[k]), k
    desc = {k: v for k, v in DESCRIPTION_TINY.items() if k != "times"}
    desc["grad.*"] = "d loss.total / d parameter for every parameter with at most one axis"
    desc["train activations"] = "d0, d0_full, disp.k, disp_full.k (IGEV self-fed residual loop)"
    itensors = dict(stored_inputs)
    keep = ("infer.", "loss.", "grad.", "state_after.", "d0", "disp.", "disp_full.")
    itensors.update({k: v for k, v in run(icfg, imodel, inputs, None, "small").items() if k.startswith(keep)})
    out["igev_tiny"] = (serialize(itensors, metadata(icfg, desc, {"fixture": "igev_tiny"})), count(imodel))

    print("verify_tiny:")
    model.load_state_dict(tiny_state)
    model.eval()
    rec = model.trace(pl, pr, VERIFY_ITERS)
    assert torch.equal(rec["final"], model.infer(pl, pr, iters=VERIFY_ITERS))
    vtensors = {"input.left": pl, "input.right": pr}
    vtensors.update({k: v.contiguous() for k, v in rec.items()})
    vmeta = metadata(cfg, {"*": "dmio verify reference without model.* weights (splitmix64 formula)"},
                     {"fixture": "verify_tiny", "iters": str(VERIFY_ITERS)})
    out["verify_tiny"] = (serialize(vtensors, vmeta), count(model))
    return out


def state_dict_shapes() -> bytes:
    """``state_dict_shapes.json``: every state_dict key (parameters, buffers, both alias names;
    ``num_batches_tracked`` left out) and its shape for the full-size ``igev`` and ``dmio``
    presets, sorted, so the Rust network's names and shapes can be checked against the spec's
    tables (§20) as this mirror builds them."""
    torch.manual_seed(0)
    tables = {}
    for name in ("igev", "dmio"):
        sd = DMIO(Config.preset_named(name)).state_dict()
        tables[name] = {k: list(v.shape) for k, v in sorted(sd.items()) if not k.endswith("num_batches_tracked")}
    return (json.dumps(tables, sort_keys=True, separators=(",", ":")) + "\n").encode()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--check", action="store_true", help="write nothing; exit 1 if a fixture is missing or differs")
    args = ap.parse_args(argv)
    torch.set_num_threads(2)
    torch.use_deterministic_algorithms(True)
    check_counts()
    check_config()
    for name, shape, j, z, u, v64, v32 in weights.self_check():
        if name == "feature.conv_stem.weight" and j < 3:
            print(f"weights: {name}{list(shape)} j={j}: z={z:#018x} u={u!r} value={v64!r} f32={v32!r}")
    check_units()
    check_warm_start()
    OUT_DIR.mkdir(parents=True, exist_ok=True)
    stale = []
    files = {f"{name}.safetensors": (blob, params) for name, (blob, params) in build().items()}
    files["state_dict_shapes.json"] = (state_dict_shapes(), 0)
    for name, (blob, params) in files.items():
        path = OUT_DIR / name
        same = path.exists() and path.read_bytes() == blob
        if not same:
            stale.append(name)
            if not args.check:
                path.write_bytes(blob)
        status = "ok" if same else ("STALE" if args.check else "written")
        print(f"{name:<12} params {params:>9,}  {len(blob):>11,} B  {status}")
    return 1 if (args.check and stale) else 0


if __name__ == "__main__":
    sys.exit(main())
