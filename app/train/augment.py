"""Training samples from frames: random scale/shift/flip and photometric augmentation, and crops.

Boxes are (x1, y1, x2, y2) in continuous pixel-edge coordinates and follow their pixels exactly
through every transform. Boxes that become too small (or, in a crop, mostly cut off) leave the
labels; a caller that passes a ``dropped`` list gets them back (``--ignore-small`` turns them into
regions where the heat map is not taught "background").
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from uavtune.train.recipe import CROP_GRID, MIN_BOX, PAD

#: the views' scale range (log-uniform); a far view (``far``) goes below its lower end
SCALE = (0.6, 1.5)


def augment(
    img: np.ndarray,
    boxes: np.ndarray,
    rng: np.random.Generator,
    min_wh: tuple[float, float] = MIN_BOX,
    dropped: list | None = None,
    others: np.ndarray | None = None,
    far: tuple[float, float] | None = None,
    info: dict | None = None,
):
    """Scale/shift/flip, exposure, blur, noise. Boxes smaller than ``min_wh`` afterwards leave the
    labels; with a ``dropped`` list they are appended to it (the caller may make them "ignore").
    ``others`` (boxes of things that are not targets: a bird, an aeroplane) follow the same
    transform and are returned third, whatever their size, while any part is in the image.

    The scale is log-uniform in ``SCALE``; ``far`` = (share, lowest) shrinks that share of the views
    to a scale between ``lowest`` and ``SCALE``'s lower end instead (the scene as from up to 1/lowest times farther,
    on the pad colour). Without it no extra random number is drawn (earlier recipes repeat). An
    ``info`` dict gets the view's ``scale`` and whether it was ``far``."""
    H, W = img.shape[:2]
    shrunk = far is not None and far[0] > 0 and rng.random() < far[0]
    lo, hi = (far[1], SCALE[0]) if shrunk else SCALE
    s = float(np.exp(rng.uniform(math.log(lo), math.log(hi))))
    if info is not None:
        info.update(scale=s, far=shrunk)
    tx = rng.uniform(-0.25, 0.25) * W + (1 - s) * W / 2
    ty = rng.uniform(-0.25, 0.25) * H + (1 - s) * H / 2
    flip = rng.random() < 0.5
    a = -s if flip else s
    M = np.array([[a, 0, tx + (W * s if flip else 0)], [0, s, ty]], np.float32)
    out = cv2.warpAffine(
        img, M, (W, H), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=(PAD, PAD, PAD)
    )
    b = _move(boxes, a, M[0, 2], s, ty, W, H)
    if len(b):
        wh = b[:, 2:] - b[:, :2]
        big = (wh[:, 0] >= min_wh[0]) & (wh[:, 1] >= min_wh[1])
        if dropped is not None:
            dropped.extend(b[~big & (wh[:, 0] > 0) & (wh[:, 1] > 0)])
        b = b[big]
    if others is not None:
        o = _move(others, a, M[0, 2], s, ty, W, H)
        others = o[(o[:, 2] > o[:, 0]) & (o[:, 3] > o[:, 1])]
    x = out.astype(np.float32)
    if rng.random() < 0.3:
        k = float(rng.uniform(0.4, 1.3))
        x = cv2.GaussianBlur(x, (0, 0), k)
    gain = float(np.exp(rng.uniform(-0.45, 0.35)))
    gamma = float(np.exp(rng.uniform(-0.3, 0.3)))
    cast = rng.uniform(0.9, 1.1, 3).astype(np.float32)
    x = 255.0 * np.power(np.clip(x * (gain / 255.0), 0, 1), gamma) * cast
    if rng.random() < 0.5:
        x += rng.normal(0, rng.uniform(1, 8), x.shape).astype(np.float32)
    if rng.random() < 0.15:
        x = np.repeat(x.mean(2, keepdims=True), 3, 2)
    img_out = np.clip(x, 0, 255).astype(np.uint8)
    return (img_out, b) if others is None else (img_out, b, others)


def _move(boxes: np.ndarray, a: float, tx: float, s: float, ty: float, W: int, H: int) -> np.ndarray:
    """Boxes (pixel edges) through x' = a x + tx, y' = s y + ty (pixel centres), clipped to W x H."""
    b = np.asarray(boxes, np.float32).reshape(-1, 4).copy()
    if not len(b):
        return b
    # warpAffine maps pixel CENTRES (a pixel's centre at an integer); boxes are in pixel EDGES
    # (pixel i spans [i, i + 1]): edge -> centre (-0.5), M, centre -> edge (+0.5). Edges sent
    # through M as they are would put a flipped label 0.5 + 0.5 s px left of its drone (about
    # 1 px) and a scaled one 0.5 (1 - s) px off: a centre bias the model learns, which costs
    # the boxes of a few pixels IoU (far AP50 0.44 without this correction, 0.59 with it)
    xs = (b[:, [0, 2]] - 0.5) * a + tx + 0.5
    b[:, 0], b[:, 2] = xs.min(1), xs.max(1)
    b[:, [1, 3]] = (b[:, [1, 3]] - 0.5) * s + ty + 0.5
    b[:, [0, 2]] = b[:, [0, 2]].clip(0, W)
    b[:, [1, 3]] = b[:, [1, 3]].clip(0, H)
    return b


def crop(
    img: np.ndarray,
    boxes: np.ndarray,
    rng: np.random.Generator,
    cw: int,
    ch: int,
    p_target: float = 0.8,
    min_wh: tuple[float, float] = MIN_BOX,
    dropped: list | None = None,
    others: np.ndarray | None = None,
    return_others: bool = False,
):
    """A cw x ch training crop (origin on the CROP_GRID grid), around a target with probability p_target.
    ``others`` (non-targets, see augment) are places to crop around as well: a crop of a bird clip
    is centred on the bird, a hard negative; with ``return_others`` they are returned too, in crop
    coordinates, kept by the same rule as the targets (the 3-class head's bird / aircraft targets).
    With a ``dropped`` list: its boxes (frame coordinates) are moved into the crop in place, and the
    boxes the crop leaves out of the labels (too small, or less than 40 % inside) are added to it."""
    H, W = img.shape[:2]
    focus = boxes if others is None or not len(others) else np.concatenate([boxes.reshape(-1, 4), others])
    if len(focus) and rng.random() < p_target:
        b = focus[int(rng.integers(len(focus)))]
        cx, cy = (b[0] + b[2]) / 2, (b[1] + b[3]) / 2
        x0 = int(np.clip(cx - rng.uniform(0.15, 0.85) * cw, 0, W - cw))
        y0 = int(np.clip(cy - rng.uniform(0.15, 0.85) * ch, 0, H - ch))
    else:
        x0, y0 = int(rng.integers(0, W - cw + 1)), int(rng.integers(0, H - ch + 1))
    x0, y0 = x0 // CROP_GRID * CROP_GRID, y0 // CROP_GRID * CROP_GRID
    out = img[y0 : y0 + ch, x0 : x0 + cw]

    def into_crop(bx: np.ndarray):
        q = bx.copy()
        if not len(q):
            return q, np.zeros(0, bool)
        q[:, [0, 2]] = (q[:, [0, 2]] - x0).clip(0, cw)
        q[:, [1, 3]] = (q[:, [1, 3]] - y0).clip(0, ch)
        full = bx[:, 2:] - bx[:, :2]
        wh = q[:, 2:] - q[:, :2]
        ok = (wh[:, 0] >= min_wh[0]) & (wh[:, 1] >= min_wh[1]) & (wh[:, 0] * wh[:, 1] >= 0.4 * full[:, 0] * full[:, 1])
        return q, ok

    b_all, keep = into_crop(boxes)
    b = b_all[keep] if len(b_all) else b_all
    if dropped is not None:
        for k, q in enumerate(dropped):  # the caller's (augmentation's) dropped boxes
            q = np.asarray(q, np.float32).copy()
            q[[0, 2]] = (q[[0, 2]] - x0).clip(0, cw)
            q[[1, 3]] = (q[[1, 3]] - y0).clip(0, ch)
            dropped[k] = q
        if len(boxes):
            dropped.extend(b_all[~keep])
    if return_others:
        o, ok = into_crop(np.asarray(others if others is not None else np.zeros((0, 4)), np.float32).reshape(-1, 4))
        return out, b, o[ok] if len(o) else o
    return out, b


def far_tiles(shape: tuple[int, ...], scale: float) -> tuple[int, int, int, int]:
    """The tiles of :func:`far_view` for frames of ``shape`` at ``scale``: (tile width, tile height,
    tiles across, tiles down)."""
    H, W = shape[:2]
    tw, th = max(math.ceil(W * scale - 1e-9), 1), max(math.ceil(H * scale - 1e-9), 1)
    return tw, th, math.ceil(W / tw), math.ceil(H / th)


def far_view(frames: list[np.ndarray], boxes: list[np.ndarray], scale: float) -> tuple[np.ndarray, np.ndarray]:
    """Frames shown farther away: each shrunk by ``scale`` (area average, as a camera farther off
    would sample it) and laid side by side, row by row, into one frame of the first one's size
    (the last row and column cut at its edge). ``frames`` needs one per tile (:func:`far_tiles`);
    ``boxes`` (per frame, (n, 4) pixel edges) follow their pixels; a box whose centre is cut off
    leaves. Returns (the frame, its boxes)."""
    H, W = frames[0].shape[:2]
    tw, th, *n = far_tiles(frames[0].shape, scale)
    if len(frames) < n[0] * n[1]:
        raise ValueError(f"far_view at scale {scale:g} needs {n[0] * n[1]} frames, got {len(frames)}")
    out = np.zeros((H, W, 3), np.uint8)
    kept = []
    for j in range(n[0] * n[1]):
        r, c = divmod(j, n[0])
        img = frames[j]
        small = cv2.resize(img, (tw, th), interpolation=cv2.INTER_AREA)
        y0, x0 = r * th, c * tw
        h, w = min(th, H - y0), min(tw, W - x0)
        out[y0 : y0 + h, x0 : x0 + w] = small[:h, :w]
        b = np.asarray(boxes[j], float).reshape(-1, 4)
        if len(b):
            sx, sy = tw / img.shape[1], th / img.shape[0]
            b = b * np.array([sx, sy, sx, sy]) + np.array([x0, y0, x0, y0])
            cx, cy = (b[:, 0] + b[:, 2]) / 2, (b[:, 1] + b[:, 3]) / 2
            inside = (cx < x0 + w) & (cy < y0 + h)
            kept.append(np.minimum(b[inside], [W, H, W, H]))
    return out, (np.concatenate(kept) if kept else np.zeros((0, 4)))
