#!/usr/bin/env python3
"""PyTorch reference trajectory of AdamW with gradient clipping and IGEV's one-cycle schedule.

Writes ``tests/fixtures/optim/adamw_trajectory.safetensors`` holding, in float32:

    w0, w1                     the initial values of two parameters
    grad.<step>.w0, ...w1      the raw gradient fed at each step (before clipping)
    after.<step>.w0, ...w1     the parameters after each optimiser step
    lr                         the learning rate used at each step (float64)

for 20 steps of: set gradients, ``clip_grad_norm_(max_norm=1.0)``, ``AdamW.step()``,
``OneCycleLR.step()``, with IGEV's settings (spec §18.1: betas (0.9, 0.999), eps 1e-8, weight
decay 1e-5, max lr 2e-4, pct_start 0.01, linear annealing, no momentum cycling). To make the 20
steps cross the warm-up and reach the annealing phase, ``total_steps`` is 250 (warm-up ends at
step 1.5). Gradient scales vary so that clipping is active on some steps and not on others.

Run from the repository root: ``.venv/bin/python tests/reference/optim_reference.py``
"""

from __future__ import annotations

import torch

from fixture_lib import REPO_ROOT, configure_torch, serialize

STEPS = 20
TOTAL_STEPS = 250
OUT = REPO_ROOT / "tests" / "fixtures" / "optim" / "adamw_trajectory.safetensors"


def main() -> None:
    configure_torch()
    gen = torch.Generator().manual_seed(4)
    w0 = torch.randn(3, 4, generator=gen, dtype=torch.float64).float().requires_grad_()
    w1 = torch.randn(5, generator=gen, dtype=torch.float64).float().requires_grad_()
    tensors = {"w0": w0.detach().clone(), "w1": w1.detach().clone()}
    opt = torch.optim.AdamW([w0, w1], lr=2e-4, betas=(0.9, 0.999), eps=1e-8, weight_decay=1e-5)
    sched = torch.optim.lr_scheduler.OneCycleLR(
        opt, max_lr=2e-4, total_steps=TOTAL_STEPS, pct_start=0.01, cycle_momentum=False, anneal_strategy="linear"
    )
    lrs = []
    for step in range(STEPS):
        scale = 0.05 * (1 + step % 7)  # global norms from about 0.2 to 1.5: clipping on some steps
        for name, w in (("w0", w0), ("w1", w1)):
            g = (torch.randn(w.shape, generator=gen, dtype=torch.float64) * scale).float()
            w.grad = g.clone()
            tensors[f"grad.{step}.{name}"] = g
        torch.nn.utils.clip_grad_norm_([w0, w1], max_norm=1.0)
        lrs.append(opt.param_groups[0]["lr"])
        opt.step()
        sched.step()
        tensors[f"after.{step}.w0"] = w0.detach().clone()
        tensors[f"after.{step}.w1"] = w1.detach().clone()
    tensors["lr"] = torch.tensor(lrs, dtype=torch.float64)
    meta = {"torch_version": torch.__version__, "generator": "tests/reference/optim_reference.py",
            "steps": str(STEPS), "total_steps": str(TOTAL_STEPS)}
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_bytes(serialize(tensors, meta))
    print(f"wrote {OUT.relative_to(REPO_ROOT)} ({OUT.stat().st_size} bytes), lrs {lrs[0]:.3e} .. {lrs[-1]:.3e}")


if __name__ == "__main__":
    main()
