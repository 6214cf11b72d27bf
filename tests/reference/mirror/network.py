"""The whole DMIO / IGEV network (spec §2–§16), state_dict names as spec §20 / §20.6.

``DMIO(cfg)``:
* ``train_forward(left, right, gt, valid, times=None, iters=None, record=None)`` — the training
  forward (§15.1 IGEV self-fed residual loop, or §15.3 DMIO teacher-forced bridge); returns
  ``(d0_full, [d_1^full … d_N^full])``;
* ``infer(left, right, iters=None)`` — inference (§15.1 test mode / §15.4), with the §4 padding to a
  multiple of 32 and the crop back; returns the final full-resolution disparity.
Images are ``[B, 3, H, W]`` in [0, 255]. Call ``set_training_mode()`` / ``eval()`` first.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from layers_blocks import BasicConv, BasicConvIN, Conv2x, FeatureAtt

from .bridge import bridge_state, beta
from .context import MultiBasicEncoder, context_attention
from .cost import Hourglass, gwc_volume, soft_argmin
from .feature import Feature, Stem
from .geometry import GeometryVolume
from .update import UpdateBlock
from .upsample import context_upsample


def normalise(img):
    """§4: ``2·(I/255) − 1``."""
    return 2.0 * (img / 255.0) - 1.0


def pad_amounts(h, w, divis=32):
    """§4 ("sintel" mode): ``(left, right, top, bottom)``."""
    ph = (divis - h % divis) % divis
    pw = (divis - w % divis) % divis
    return pw // 2, pw - pw // 2, ph // 2, ph - ph // 2


def gt_quarter(gt, valid, fallback, max_disp):
    """§15.3 / A2: ``Dgt4[y, x] = gt[4y, 4x]/4``, and ``fallback`` (the detached ``D0``) where that
    pixel is invalid (``valid < 0.5``, ``|gt| ≥ max_disp`` or not finite)."""
    g = gt[:, :, ::4, ::4]
    v = valid[:, :, ::4, ::4]
    ok = (v >= 0.5) & torch.isfinite(g) & (g.abs() < max_disp)
    return torch.where(ok, g / 4.0, fallback)


class DMIO(nn.Module):
    def __init__(self, cfg):
        super().__init__()
        cfg.validate()
        self.cfg = cfg
        f4, f8, f16, f32 = cfg.features
        s2, s4 = cfg.stem
        g = cfg.groups
        self.feature = Feature(cfg)
        self.stem_2 = Stem(3, s2, 2)
        self.stem_4 = Stem(s2, s4, 2)
        self.spx = nn.Sequential(nn.ConvTranspose2d(2 * s2, 9, kernel_size=4, stride=2, padding=1))
        self.spx_2 = Conv2x(cfg.spx4, s2, True, block=BasicConvIN)
        self.spx_4 = Stem(f4, cfg.spx4, 1)
        self.spx_gru = nn.Sequential(nn.ConvTranspose2d(2 * s2, 9, kernel_size=4, stride=2, padding=1))
        self.spx_2_gru = Conv2x(cfg.mask, s2, True, block=BasicConv)
        self.conv = BasicConvIN(f4, f4, kernel_size=3, padding=1, stride=1)
        self.desc = nn.Conv2d(f4, f4, kernel_size=1, padding=0, stride=1)
        self.corr_stem = BasicConv(g, g, is_3d=True, kernel_size=3, stride=1, padding=1)
        self.corr_feature_att = FeatureAtt(g, f4)
        self.cost_agg = Hourglass(g, cfg.features)
        self.classifier = nn.Conv3d(g, 1, 3, 1, 1, bias=False)
        self.cnet = MultiBasicEncoder(cfg.context, cfg.hidden)
        self.context_zqr_convs = nn.ModuleList(
            [nn.Conv2d(cfg.hidden, 3 * cfg.hidden, 3, padding=1) for _ in range(3)])
        self.update_block = UpdateBlock(cfg)
        ca = context_attention(cfg)
        if ca is not None:
            self.context_att = ca
        self.has_context_att = ca is not None

    # ---- modes ------------------------------------------------------------------------------

    def set_training_mode(self):
        """§18.4: everything in train mode, then every 2-D BatchNorm back to eval (frozen stats)."""
        self.train()
        for m in self.modules():
            if isinstance(m, nn.BatchNorm2d):
                m.eval()
        return self

    # ---- stages -----------------------------------------------------------------------------

    def encode(self, left, right, with_spx, rec):
        """Everything before the iterations: returns a dict of the prepared state."""
        cfg = self.cfg
        i1, i2 = normalise(left), normalise(right)
        fl, fr = self.feature(i1), self.feature(i2)
        stem_2x = self.stem_2(i1)
        stem_4x = self.stem_4(stem_2x)
        stem_4y = self.stem_4(self.stem_2(i2))
        rec.update({"feat.x4": fl[0], "feat.x8": fl[1], "feat.x16": fl[2], "feat.x32": fl[3],
                    "stem_2x": stem_2x, "stem_4x": stem_4x})
        fl[0] = torch.cat([fl[0], stem_4x], dim=1)
        fr[0] = torch.cat([fr[0], stem_4y], dim=1)
        ml = self.desc(self.conv(fl[0]))
        mr = self.desc(self.conv(fr[0]))
        gwc = gwc_volume(ml, mr, cfg.levels, cfg.groups)
        rec.update({"desc.left": ml, "desc.right": mr, "gwc": gwc})
        vol = self.corr_feature_att(self.corr_stem(gwc), fl[0])
        geo_volume = self.cost_agg(vol, fl)
        d0 = soft_argmin(self.classifier(geo_volume).squeeze(1))
        rec.update({"geo_volume": geo_volume, "d0": d0})
        spx = None
        if with_spx:
            x = self.spx_2(self.spx_4(fl[0]), stem_2x)
            spx = torch.softmax(self.spx(x), dim=1)

        cnet = self.cnet(i1)
        net = [torch.tanh(h) for h, _ in cnet]
        ctx = [torch.relu(c) for _, c in cnet]
        if self.has_context_att:
            ctx = [att(c) for att, c in zip(self.context_att, ctx)]
        inp = []
        for lvl, (conv, c) in enumerate(zip(self.context_zqr_convs, ctx)):
            cz, cr, cq = conv(c).split(self.cfg.hidden, dim=1)
            inp.append((cz, cr, cq))
            rec.update({f"context.{lvl}": c, f"hidden.{lvl}": net[lvl],
                        f"gates.{lvl}.z": cz, f"gates.{lvl}.r": cr, f"gates.{lvl}.q": cq})
        geo = GeometryVolume(geo_volume, ml, mr)
        return {"d0": d0, "spx": spx, "stem_2x": stem_2x, "net": net, "inp": inp, "geo": geo}

    def upsample_disp(self, disp, mask_feat, stem_2x):
        w = torch.softmax(self.spx_gru(self.spx_2_gru(mask_feat, stem_2x)), dim=1)
        return context_upsample(4.0 * disp, w)

    def step(self, st, net, state, t, k, rec):
        """One iteration on the (detached) disparity input ``state``; ``t`` = per-sample times or None."""
        geo = st["geo"].lookup(state)
        if k == 0:
            rec["lookup.0"] = geo
        t_e = self.update_block.time_embedding(t) if self.cfg.time_encoder else None
        if self.cfg.hide_free:
            net = list(st["net"])
        return self.update_block(net, st["inp"], geo, state, t_e)

    # ---- forwards ---------------------------------------------------------------------------

    def train_forward(self, left, right, gt, valid, times=None, iters=None, record=None):
        """Training forward. ``times`` ``[N, B]`` (bridge rule only; drawn by the caller with
        ``bridge.training_times``). Returns ``(d0_full, preds_full)``."""
        cfg = self.cfg
        n = iters or cfg.train_iters
        rec = record if record is not None else {}
        st = self.encode(left, right, True, rec)
        d0 = st["d0"]
        d0_full = context_upsample(4.0 * d0, st["spx"])
        rec["d0_full"] = d0_full
        net = st["net"]
        preds = []
        if cfg.update == "residual":
            disp = d0
            for k in range(n):
                disp = disp.detach()
                net, mask, delta = self.step(st, net, disp, None, k, rec)
                disp = disp + delta
                rec[f"disp.{k}"] = disp
                preds.append(self.upsample_disp(disp, mask, st["stem_2x"]))
        else:
            assert times is not None and len(times) == n
            d0_bar = d0.detach()
            gt4 = gt_quarter(gt, valid, d0_bar, cfg.max_disp)
            prev = d0_bar
            for k in range(n):
                tk = [float(v) for v in times[k]]
                if cfg.training == "teacher_forced":
                    state = bridge_state(gt4, d0_bar, tk, cfg.schedule, cfg.bridge)
                else:
                    state = prev.detach()
                net, mask, v = self.step(st, net, state, tk, k, rec)
                disp = d0_bar + v
                prev = disp
                rec[f"disp.{k}"] = disp
                preds.append(self.upsample_disp(disp, mask, st["stem_2x"]))
        for k, p in enumerate(preds):
            rec[f"disp_full.{k}"] = p
        return d0_full, preds

    @torch.no_grad()
    def trace(self, left, right, iters):
        """Inference like ``infer`` (call ``eval()`` first), returning every intermediate under the
        names of ``dmio verify`` (src/dmio/trace.rs): the padded computation's features, volumes,
        ``d0``, context, ``lookup.k``, ``disp.k``, ``disp_full.k``, and ``final`` cropped."""
        cfg = self.cfg
        h, w = left.shape[-2:]
        pl, pr, pt, pb = pad_amounts(h, w)
        left = F.pad(left, (pl, pr, pt, pb), mode="replicate")
        right = F.pad(right, (pl, pr, pt, pb), mode="replicate")
        rec = {}
        st = self.encode(left, right, False, rec)
        d0, net, state = st["d0"], st["net"], st["d0"]
        for k in range(iters):
            t = [k / iters] * left.shape[0] if cfg.time_encoder else None
            rec[f"lookup.{k}"] = st["geo"].lookup(state)
            net, mask, out = self.step(st, net, state, t, k, {})
            if cfg.update == "residual":
                state = final = state + out
            else:
                final = d0 + out
                state = d0 + (1.0 - beta(cfg.schedule, (k + 1) / iters)) * out if cfg.reproject else final
            rec[f"disp.{k}"] = final
            rec[f"disp_full.{k}"] = self.upsample_disp(final, mask, st["stem_2x"])
        rec["final"] = rec[f"disp_full.{iters - 1}"][..., pt:pt + h, pl:pl + w]
        return rec

    @torch.no_grad()
    def infer(self, left, right, iters=None):
        """Inference (call ``eval()`` first): pads to a multiple of 32 (edge replication), runs N
        iterations and crops back. Returns ``[B, 1, H, W]``."""
        cfg = self.cfg
        n = iters or cfg.infer_iters
        h, w = left.shape[-2:]
        pl, pr, pt, pb = pad_amounts(h, w)
        left = F.pad(left, (pl, pr, pt, pb), mode="replicate")
        right = F.pad(right, (pl, pr, pt, pb), mode="replicate")
        st = self.encode(left, right, False, {})
        d0 = st["d0"]
        net = st["net"]
        state = d0
        for k in range(n):
            t = [k / n] * left.shape[0] if cfg.time_encoder else None
            net, mask, out = self.step(st, net, state, t, k, {})
            if cfg.update == "residual":
                state = state + out
                final = state
            else:
                final = d0 + out
                if cfg.reproject:
                    state = d0 + (1.0 - beta(cfg.schedule, (k + 1) / n)) * out
                else:
                    state = final
        up = self.upsample_disp(final, mask, st["stem_2x"])
        return up[..., pt:pt + h, pl:pl + w]


# ---- initialisation (§18.5) -----------------------------------------------------------------


@torch.no_grad()
def init_weights(model: DMIO, gen: torch.Generator):
    """§18.5: PyTorch defaults everywhere (already applied by construction; redrawn here from
    ``gen`` for determinism), Kaiming-normal fan-out for the context-encoder convs, timm's init for
    the trunk convs, BN 1/0, zero-init of the DMIO additions' output layers."""
    def uniform_(t, bound):
        t.copy_((torch.rand(t.shape, generator=gen, dtype=torch.float64) * 2 - 1) * bound)

    def normal_(t, std):
        t.copy_(torch.randn(t.shape, generator=gen, dtype=torch.float64) * std)

    for name, m in model.named_modules():
        if isinstance(m, (nn.Conv2d, nn.Conv3d, nn.ConvTranspose2d, nn.ConvTranspose3d, nn.Linear)):
            w = m.weight
            if isinstance(m, (nn.ConvTranspose2d, nn.ConvTranspose3d)):
                fan_in = w.shape[1] * math.prod(w.shape[2:])
            else:
                fan_in = math.prod(w.shape[1:])
            if name.startswith("cnet."):
                normal_(w, math.sqrt(2.0 / (w.shape[0] * math.prod(w.shape[2:]))))
            elif name.startswith("feature.") and not any(s in name for s in ("deconv", "conv4")):
                normal_(w, math.sqrt(2.0 / (math.prod(w.shape[2:]) * w.shape[0] / m.groups)))
            else:
                uniform_(w, 1.0 / math.sqrt(fan_in))  # kaiming_uniform(a=√5) = U(±1/√fan_in)
            if m.bias is not None:
                uniform_(m.bias, 1.0 / math.sqrt(fan_in))
        elif isinstance(m, (nn.BatchNorm2d, nn.BatchNorm3d, nn.LayerNorm)):
            m.weight.fill_(1.0)
            m.bias.zero_()
    for name, p in model.named_parameters():
        if name.endswith("norm1.body.weight") or name.endswith("norm2.body.weight"):
            p.fill_(1.0)
        elif name.endswith("body.bias"):
            p.zero_()
        elif name.endswith("temperature"):
            p.fill_(1.0)
        elif name.endswith("an_bias") or name.endswith("na_bias"):
            normal_(p, 0.02)
    zero = ["update_block.time_encoder.mlp.2", "update_block.encoder.time_proj_c",
            "update_block.encoder.time_proj_d", "update_block.agent_att.proj"]
    zero += [f"context_att.{lvl}.attn.project_out" for lvl in range(3)]
    for name, m in model.named_modules():
        if name in zero:
            m.weight.zero_()
            if getattr(m, "bias", None) is not None:
                m.bias.zero_()
    return model
