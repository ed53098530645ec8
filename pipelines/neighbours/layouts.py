"""The output layouts of YOLO-family ONNX detectors, and their decoding into boxes in network
pixels (continuous coordinates): the decoders, greedy NMS and the IoU matrix.

Layouts (``N`` anchors, ``nc`` classes, input ``H x W``; ``cells(S) = sum_s ceil(H/s) ceil(W/s)``
over the strides ``S``, by default 8, 16, 32, or 8..64 for P6 models):

=================  =========================  ==========================================================
layout             output                     recognised when
=================  =========================  ==========================================================
``yolov5``         ``[1, N, 5+nc]`` decoded:  ``N = 3 cells(S)`` (YOLOv5/v7: three anchors per cell)
                   cx, cy, w, h, obj, cls...
``yolox``          ``[1, N, 5+nc]`` raw       ``N = cells(S)`` and the values are grid offsets:
                                              xy = (p + grid) * stride, wh = exp(p) * stride
``yolox_decoded``  ``[1, N, 5+nc]`` decoded   ``N = cells(S)`` and the values are pixels (a YOLOX export
                                              with ``decode_in_inference``); decoded as yolov5. Only
                                              when stated: the same shape could be a transposed YOLOv8
``yolov8_transposed`` ``[1, N, 4+nc]``        the same, stated (``layout``, or as many class ``names``
                                              as columns - 4)
``yolov8``         ``[1, 4+nc, N]``           ``N = cells(S)`` (YOLOv8/11, YOLOv5u: no objectness)
``e2e``            ``[1, K, 6]``              last dim 6 and ``K`` no anchor count: x1, y1, x2, y2,
                                              score, class in input pixels (YOLOv10, NMS exports)
``fastestdet``     ``[1, 5+nc, H/16, W/16]``  a 4-D grid at stride 16: obj, tx, ty, tw, th, cls...;
                                              cx = (col + tanh tx) / gw, w = sigmoid(tw) (normalised),
                                              score = obj^0.6 cls^0.4
=================  =========================  ==========================================================

Which layout a model has is recognised by :class:`~.detector.Detector` from its output shapes
(and, for ``[1, N, 5+nc]``, a probe inference). Scores: for each anchor the best over the
requested ``classes`` (obj * cls for layouts with objectness); NMS is greedy and class-agnostic
over those boxes (every UAV class is one kind of object here), applied to every layout including
e2e.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

LAYOUTS = ("yolov5", "yolox", "yolox_decoded", "yolov8", "yolov8_transposed", "e2e", "fastestdet")
STRIDE_SETS = ((8, 16, 32), (8, 16, 32, 64))


def anchor_grid(
    width: int, height: int, strides: Sequence[int], per_cell: int = 1, anchor_major: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """Grid cell (gx, gy) and stride of every anchor, level by level, rows then columns.

    ``per_cell`` = 3 repeats each level for YOLOv5's anchors (anchor outermost, as its Detect
    layer flattens (anchor, y, x))."""
    g, s = [], []
    for st in strides:
        gh, gw = math.ceil(height / st), math.ceil(width / st)
        yy, xx = np.meshgrid(np.arange(gh), np.arange(gw), indexing="ij")
        lvl = np.column_stack((xx.ravel(), yy.ravel())).astype(np.float32)
        lvl = np.tile(lvl, (per_cell, 1)) if anchor_major else np.repeat(lvl, per_cell, axis=0)
        g.append(lvl)
        s.append(np.full(len(lvl), st, np.float32))
    return np.concatenate(g), np.concatenate(s)


def n_cells(width: int, height: int, strides: Sequence[int]) -> int:
    return int(sum(math.ceil(height / s) * math.ceil(width / s) for s in strides))


def _select(scores_all: np.ndarray, classes: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """Best score and its class id among ``classes`` (None: all) per row of (N, nc)."""
    if classes is not None:
        sub = scores_all[:, classes]
        j = np.argmax(sub, axis=1)
        return sub[np.arange(len(sub)), j], classes[j]
    j = np.argmax(scores_all, axis=1)
    return scores_all[np.arange(len(scores_all)), j], j


def _cxcywh_to_xyxy(b: np.ndarray) -> np.ndarray:
    out = np.empty_like(b, dtype=np.float64)
    out[:, 0] = b[:, 0] - b[:, 2] / 2
    out[:, 1] = b[:, 1] - b[:, 3] / 2
    out[:, 2] = b[:, 0] + b[:, 2] / 2
    out[:, 3] = b[:, 1] + b[:, 3] / 2
    return out


def decode_obj(out: np.ndarray, conf: float, classes) -> tuple:
    """[N, 5+nc] decoded cx, cy, w, h, obj, cls... -> (xyxy, score, class)."""
    obj = out[:, 4]
    keep = obj >= conf  # score = obj * cls <= obj
    o = out[keep]
    sc, cl = _select(o[:, 5:] * o[:, 4:5], classes)
    k = sc >= conf
    return _cxcywh_to_xyxy(o[k, :4]), sc[k], cl[k]


def decode_yolox(out: np.ndarray, grid: np.ndarray, stride: np.ndarray, conf: float, classes) -> tuple:
    """[N, 5+nc] raw YOLOX: xy = (p + grid) * stride, wh = exp(p) * stride."""
    keep = out[:, 4] >= conf
    o = out[keep]
    sc, cl = _select(o[:, 5:] * o[:, 4:5], classes)
    k = sc >= conf
    o, g, s = o[k], grid[keep][k], stride[keep][k]
    cxcy = (o[:, :2] + g) * s[:, None]
    wh = np.exp(np.minimum(o[:, 2:4], 20.0)) * s[:, None]
    return _cxcywh_to_xyxy(np.column_stack((cxcy, wh))), sc[k], cl[k]


def decode_v8(out: np.ndarray, conf: float, classes) -> tuple:
    """[4+nc, N] cx, cy, w, h, cls... (no objectness)."""
    cls = out[4:] if classes is None else out[4:][classes]
    j = np.argmax(cls, axis=0)
    sc = cls[j, np.arange(cls.shape[1])]
    k = sc >= conf
    cl = j[k] if classes is None else classes[j[k]]
    return _cxcywh_to_xyxy(out[:4, k].T), sc[k], cl


def decode_e2e(out: np.ndarray, conf: float, classes) -> tuple:
    """[K, 6] x1, y1, x2, y2, score, class (input pixels)."""
    cl = np.round(out[:, 5]).astype(np.int64)
    k = out[:, 4] >= conf
    if classes is not None:
        k &= np.isin(cl, classes)
    return out[k, :4].astype(np.float64), out[k, 4], cl[k]


def decode_fastestdet(out: np.ndarray, width: int, height: int, conf: float, classes) -> tuple:
    """[5+nc, gh, gw] FastestDet (the normalised box is scaled to the input size)."""
    c, gh, gw = out.shape
    o = out.reshape(c, gh * gw).T
    cls = o[:, 5:] if classes is None else o[:, 5:][:, classes]
    j = np.argmax(cls, axis=1)
    cmax = np.maximum(cls[np.arange(len(cls)), j], 0.0)
    sc = np.power(np.maximum(o[:, 0], 0.0), 0.6) * np.power(cmax, 0.4)
    k = np.flatnonzero(sc >= conf)
    row, col = np.divmod(k, gw)
    ok = o[k]
    cx = (col + np.tanh(ok[:, 1])) / gw * width
    cy = (row + np.tanh(ok[:, 2])) / gh * height
    w = 1.0 / (1.0 + np.exp(-ok[:, 3])) * width
    h = 1.0 / (1.0 + np.exp(-ok[:, 4])) * height
    cl = j[k] if classes is None else classes[j[k]]
    return _cxcywh_to_xyxy(np.column_stack((cx, cy, w, h))), sc[k], cl


def iou_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU of every box of ``a`` (N,4) with every box of ``b`` (M,4), x1 y1 x2 y2."""
    a = np.asarray(a, np.float64).reshape(-1, 4)
    b = np.asarray(b, np.float64).reshape(-1, 4)
    x1 = np.maximum(a[:, None, 0], b[None, :, 0])
    y1 = np.maximum(a[:, None, 1], b[None, :, 1])
    x2 = np.minimum(a[:, None, 2], b[None, :, 2])
    y2 = np.minimum(a[:, None, 3], b[None, :, 3])
    inter = np.clip(x2 - x1, 0, None) * np.clip(y2 - y1, 0, None)
    aa = np.clip(a[:, 2] - a[:, 0], 0, None) * np.clip(a[:, 3] - a[:, 1], 0, None)
    ab = np.clip(b[:, 2] - b[:, 0], 0, None) * np.clip(b[:, 3] - b[:, 1], 0, None)
    union = aa[:, None] + ab[None, :] - inter
    return np.where(union > 0, inter / np.maximum(union, 1e-12), 0.0)


def nms(boxes: np.ndarray, scores: np.ndarray, iou: float) -> np.ndarray:
    """Greedy NMS: indices kept, best score first (ties: the lower index first). A box goes when
    its IoU with a kept, better box exceeds ``iou``."""
    scores = np.asarray(scores)
    order = np.lexsort((np.arange(len(scores)), -scores))
    if len(order) <= 1:
        return order.astype(np.int64)
    b = np.asarray(boxes, np.float64)[order]
    return order[greedy_keep(iou_matrix(b, b) > iou)].astype(np.int64)


def greedy_keep(same: np.ndarray) -> np.ndarray:
    """The rows kept by greedy suppression over boxes sorted best first: each kept box removes the
    later ones ``same[i]`` marks as the same object."""
    gone = np.zeros(len(same), bool)
    keep = []
    for i in range(len(same)):
        if gone[i]:
            continue
        keep.append(i)
        gone |= same[i]
    return np.asarray(keep, np.int64)
