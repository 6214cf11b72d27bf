"""Update operator (spec §12: motion encoder, agent attention, ConvGRUs / T-GRU, heads) and the
time encoder (§13)."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from layers_attention import AgentAttentionBlock
from layers_recurrent import ConvGRU, TimeEncoder


def pool2x(x):
    return F.avg_pool2d(x, 3, stride=2, padding=1)


def interp(x, dest):
    return F.interpolate(x, dest.shape[2:], mode="bilinear", align_corners=True)


class MotionEncoder(nn.Module):
    """IGEV ``BasicMotionEncoder`` (§12.1) with the DMIO time projections (§12.2) when ``time``."""

    def __init__(self, cor_planes, motion, hidden, time):
        super().__init__()
        self.convc1 = nn.Conv2d(cor_planes, motion, 1, padding=0)
        self.convc2 = nn.Conv2d(motion, motion, 3, padding=1)
        self.convd1 = nn.Conv2d(1, motion, 7, padding=3)
        self.convd2 = nn.Conv2d(motion, motion, 3, padding=1)
        self.conv = nn.Conv2d(2 * motion, hidden - 1, 3, padding=1)
        if time:
            self.time_proj_c = nn.Linear(hidden, motion)
            self.time_proj_d = nn.Linear(hidden, motion)
        self.time = time

    def forward(self, disp, geo, t_e=None):
        a = F.relu(self.convc2(F.relu(self.convc1(geo))))
        b = F.relu(self.convd2(F.relu(self.convd1(disp))))
        if self.time:
            a = a + self.time_proj_c(t_e)[:, :, None, None]
            b = b + self.time_proj_d(t_e)[:, :, None, None]
        m = F.relu(self.conv(torch.cat([a, b], dim=1)))
        return torch.cat([m, disp], dim=1)


class DispHead(nn.Module):
    def __init__(self, cin, hidden):
        super().__init__()
        self.conv1 = nn.Conv2d(cin, hidden, 3, padding=1)
        self.conv2 = nn.Conv2d(hidden, 1, 3, padding=1)

    def forward(self, x):
        return self.conv2(F.relu(self.conv1(x)))


class UpdateBlock(nn.Module):
    """IGEV ``BasicMultiUpdateBlock`` with 3 GRU levels, plus (DMIO) ``time_encoder``,
    ``encoder.time_proj_{c,d}``, ``agent_att`` and the T-GRU form of ``gru04``."""

    def __init__(self, cfg):
        super().__init__()
        hd = cfg.hidden
        self.encoder = MotionEncoder(cfg.cor_planes, cfg.motion, hd, cfg.time_encoder)
        self.gru04 = ConvGRU(hd, 2 * hd)
        self.gru08 = ConvGRU(hd, 2 * hd)
        self.gru16 = ConvGRU(hd, hd)
        self.disp_head = DispHead(hd, cfg.head)
        self.mask_feat_4 = nn.Sequential(nn.Conv2d(hd, cfg.mask, 3, padding=1), nn.ReLU())
        if cfg.time_encoder:
            self.time_encoder = TimeEncoder(hd, cfg.time_hidden)
        if cfg.agent_attention:
            self.agent_att = AgentAttentionBlock(hd, cfg.heads, cfg.agent_grid)
        self.cfg = cfg

    def time_embedding(self, t):
        """``t_e [B, hidden]`` for the per-sample times ``t`` (a list of Python floats)."""
        return self.time_encoder([float(v) for v in t])

    def forward(self, net, inp, geo, disp, t_e=None, record=None):
        """One iteration. ``net`` = [h04, h08, h16] (updated in place in the returned list), ``inp``
        = per level ``(cz, cr, cq)``; returns ``(net, mask_feat, delta_or_v)``. ``record``, when a
        dict, receives the motion feature under ``motion``."""
        h04, h08, h16 = net
        h16 = self.gru16(h16, *inp[2], [pool2x(h08)])
        h08 = self.gru08(h08, *inp[1], [pool2x(h04), interp(h16, h08)])
        x = self.encoder(disp, geo, t_e)
        if self.cfg.agent_attention:
            x = self.agent_att(x)
        if record is not None:
            record["motion"] = x
        h04 = self.gru04(h04, *inp[0], [x, interp(h08, h04)], t_e if self.cfg.time_encoder else None)
        return [h04, h08, h16], self.mask_feat_4(h04), self.disp_head(h04)
