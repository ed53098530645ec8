"""The detector network, its training targets and its loss.

A fully convolutional, anchor-free detector (1 or 3 classes: recipe.NAMES) at ONE output
stride (4 by default, an 80x64 grid over the 320x256 input; 8: 40x32). Backbone of plain 3x3
conv-BN-ReLU blocks down to stride 32, a light FPN back to stride 8 (and 4), and a
CenterNet-style head: a centre heat map per class (sigmoid, penalty-reduced focal loss on
Gaussian targets) and, per cell whatever its class, the centre offset from the cell centre and
log width/height (in stride units, L1 loss weighted by the heat map, plus a GIoU term).
``Export`` decodes to the YOLOv8 layout ``[1, 4+nc, N]`` = cx, cy, w, h (input pixels), a score
per class, cells in row-major order; a 3x3 max-pool peak test per class (CenterNet's "NMS")
zeroes non-peak scores, the loader's NMS does the rest.

The targets are numpy; torch is imported inside ``build_model`` and ``losses`` only, so this
module imports without it.
"""

from __future__ import annotations

import math

import numpy as np

from uavtune.train.recipe import GH, GW, IN_H, IN_W, L1_WEIGHT, STRIDE


# -- targets ---------------------------------------------------------------------------------------
def targets(boxes: np.ndarray, GH: int = GH, GW: int = GW, stride: int = STRIDE):
    """Heat map (GH, GW), regression targets (4, GH, GW): offset of the centre from the cell centre
    and log size (stride units), regression weight (GH, GW)."""
    hm = np.zeros((GH, GW), np.float32)
    reg = np.zeros((4, GH, GW), np.float32)
    wt = np.zeros((GH, GW), np.float32)
    gy, gx = np.mgrid[0:GH, 0:GW].astype(np.float32)
    cxs, cys = (gx + 0.5), (gy + 0.5)
    # large boxes first so that small ones own their cells
    order = np.argsort(-(boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1])) if len(boxes) else []
    for j in order:
        x1, y1, x2, y2 = boxes[j] / stride
        cx, cy, w, h = (x1 + x2) / 2, (y1 + y2) / 2, max(x2 - x1, 0.2), max(y2 - y1, 0.2)
        sx, sy = max(0.5, w / 6), max(0.5, h / 6)
        g = np.exp(-((cxs - cx) ** 2 / (2 * sx * sx) + (cys - cy) ** 2 / (2 * sy * sy)))
        pi, pj = min(GH - 1, max(0, int(cy))), min(GW - 1, max(0, int(cx)))
        g[pi, pj] = 1.0
        hm = np.maximum(hm, g)
        m = (g >= 0.3) & (g >= wt)
        reg[0][m] = (cx - cxs)[m]
        reg[1][m] = (cy - cys)[m]
        reg[2][m] = math.log(w)
        reg[3][m] = math.log(h)
        wt[m] = g[m]
    return hm, reg, wt


def class_targets(boxes: np.ndarray, cls: np.ndarray, nc: int, GH: int = GH, GW: int = GW, stride: int = STRIDE):
    """:func:`targets` for ``nc`` classes: heat maps (nc, GH, GW), one per class, and the regression
    targets and weight of all the boxes together (one box per cell, whatever its class)."""
    hm_all, reg, wt = targets(boxes, GH, GW, stride)
    if nc == 1:
        return hm_all[None], reg, wt
    hm = np.zeros((nc, GH, GW), np.float32)
    for k in range(nc):
        sel = cls == k
        if sel.any():
            hm[k] = targets(boxes[sel], GH, GW, stride)[0]
    return hm, reg, wt


def ignore_mask(boxes, GH: int, GW: int, stride: int) -> np.ndarray:
    """(GH, GW) 1 on the cells of "ignore" boxes (drones that are not labels: below the smallest
    labelled size, or cut by the crop) and one cell around them, else 0: there the heat map is not
    taught "background" (``--ignore-small``). The same cells of a bird or aircraft carry the
    hard-negative weight (``--hard-negative-weight``)."""
    m = np.zeros((GH, GW), np.float32)
    for q in boxes:
        x1, y1, x2, y2 = (float(v) / stride for v in q)
        if x2 <= x1 or y2 <= y1:
            continue
        i0, i1 = max(0, int(math.floor(y1)) - 1), min(GH, int(math.floor(y2)) + 2)
        j0, j1 = max(0, int(math.floor(x1)) - 1), min(GW, int(math.floor(x2)) + 2)
        m[i0:i1, j0:j1] = 1.0
    return m


# -- the network and its loss (torch) -------------------------------------------------------------
def build_model(stride: int = STRIDE, nc: int = 1):
    """(network, Export class) for output stride 8 or 4 (the stride-4 head adds one FPN level on the
    stride-4 features: finer centre offsets for boxes of a few pixels) and ``nc`` classes."""
    import torch
    from torch import nn

    def cbr(i, o, s=1, k=3):
        return nn.Sequential(nn.Conv2d(i, o, k, s, k // 2, bias=False), nn.BatchNorm2d(o), nn.ReLU(inplace=True))

    class TinyUAV(nn.Module):
        def __init__(self):
            super().__init__()
            self.s4 = nn.Sequential(cbr(3, 16, 2), cbr(16, 24, 2))
            self.s8 = nn.Sequential(cbr(24, 40, 2), cbr(40, 40))
            self.s16 = nn.Sequential(cbr(40, 64, 2), cbr(64, 64))
            self.s32 = nn.Sequential(cbr(64, 96, 2), cbr(96, 96))
            self.l32 = cbr(96, 48, k=1)
            self.l16 = cbr(64, 48, k=1)
            self.f16 = cbr(48, 48)
            self.l8 = cbr(40, 32, k=1)
            self.r16 = cbr(48, 32, k=1)
            self.f8 = cbr(32, 32)
            ch = 32
            if stride == 4:
                self.l4 = cbr(24, 24, k=1)
                self.r8 = cbr(32, 24, k=1)
                self.f4 = cbr(24, 24)
                ch = 24
            self.head = cbr(ch, ch)
            self.hm = nn.Conv2d(ch, nc, 1)
            self.reg = nn.Conv2d(ch, 4, 1)
            nn.init.constant_(self.hm.bias, -4.6)
            self.up = nn.Upsample(scale_factor=2, mode="nearest")

        def forward(self, x):
            c4 = self.s4(x)
            c8 = self.s8(c4)
            c16 = self.s16(c8)
            c32 = self.s32(c16)
            p16 = self.f16(self.l16(c16) + self.up(self.l32(c32)))
            p = self.f8(self.l8(c8) + self.up(self.r16(p16)))
            if stride == 4:
                p = self.f4(self.l4(c4) + self.up(self.r8(p)))
            h = self.head(p)
            return self.hm(h), self.reg(h)

    class Export(nn.Module):
        """Decoded YOLOv8 layout [1, 4 + nc, N]: cx, cy, w, h (input pixels), a score per class (3x3
        peaks of each class's map only)."""

        def __init__(self, net):
            super().__init__()
            self.net = net
            gh, gw = IN_H // stride, IN_W // stride
            self.n = gh * gw
            gy, gx = torch.meshgrid(
                torch.arange(gh, dtype=torch.float32), torch.arange(gw, dtype=torch.float32), indexing="ij"
            )
            self.register_buffer("gx", (gx + 0.5).reshape(1, 1, gh, gw))
            self.register_buffer("gy", (gy + 0.5).reshape(1, 1, gh, gw))

        def forward(self, x):
            hm, reg = self.net(x)
            s = torch.sigmoid(hm)
            peak = (s == torch.nn.functional.max_pool2d(s, 3, 1, 1)).to(s.dtype)
            s = s * peak
            cx = (self.gx + reg[:, 0:1]) * stride
            cy = (self.gy + reg[:, 1:2]) * stride
            w = torch.exp(reg[:, 2:3].clamp(-6, 6)) * stride
            h = torch.exp(reg[:, 3:4].clamp(-6, 6)) * stride
            return torch.cat([cx, cy, w, h, s], 1).reshape(1, 4 + nc, self.n)

    return TinyUAV(), Export


def losses(hm_logit, reg, t_hm, t_reg, t_wt, w_l1: float = L1_WEIGHT, t_ign=None, t_neg=None):
    """``hm_logit`` (B, nc, H, W) against ``t_hm`` (B, nc, H, W); ``t_ign`` (B, H, W) applies to
    every class; ``t_neg`` (B, H, W) weighs the background term per cell (hard negatives)."""
    import torch

    p = torch.sigmoid(hm_logit).clamp(1e-4, 1 - 1e-4)
    pos = (t_hm >= 1.0).float()
    neg = 1.0 - pos
    if t_ign is not None:
        neg = neg * (1.0 - t_ign[:, None])
    if t_neg is not None:
        neg = neg * t_neg[:, None]
    npos = pos.sum().clamp(min=1.0)
    lp = -(torch.log(p) * (1 - p) ** 2 * pos).sum()
    ln = -(torch.log(1 - p) * p**2 * (1 - t_hm) ** 4 * neg).sum()
    l_hm = (lp + ln) / npos
    w = t_wt
    wsum = w.sum().clamp(min=1.0)
    l1 = ((reg - t_reg).abs().sum(1) * w).sum() / wsum

    # GIoU on the weighted cells (boxes in cell units relative to the cell centre)
    def box(r):
        return (
            r[:, 0] - torch.exp(r[:, 2]) / 2,
            r[:, 1] - torch.exp(r[:, 3]) / 2,
            r[:, 0] + torch.exp(r[:, 2]) / 2,
            r[:, 1] + torch.exp(r[:, 3]) / 2,
        )

    r = reg.clamp(-6, 6)
    a, b = box(r), box(t_reg)
    ix = (torch.min(a[2], b[2]) - torch.max(a[0], b[0])).clamp(min=0)
    iy = (torch.min(a[3], b[3]) - torch.max(a[1], b[1])).clamp(min=0)
    inter = ix * iy
    ua = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    iou = inter / ua.clamp(min=1e-6)
    ex = (torch.max(a[2], b[2]) - torch.min(a[0], b[0])) * (torch.max(a[3], b[3]) - torch.min(a[1], b[1]))
    giou = iou - (ex - ua) / ex.clamp(min=1e-6)
    l_giou = ((1 - giou) * w).sum() / wsum
    return l_hm + w_l1 * l1 + 2.0 * l_giou, (l_hm.item(), l1.item(), l_giou.item())
