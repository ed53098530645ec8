"""Boxes against truth boxes by their centres: the rule the tuner and the benchmarks score with.

A box *hits* a truth box when the box's centre lies inside the truth box grown on every side by
``margin`` times its width (left, right) and height (top, bottom), and at least ``min_margin_px``.
The centre rule rather than an IoU threshold: hand-drawn labels such as the public drone videos'
are loose (a few pixels of sky around a 12-pixel drone), and a tracker's box lags or leads the
drone by a few pixels in a fast crossing, which costs a small box its IoU long before the track is
wrong. Each truth box and each box is matched at most once; among the candidate pairs the closest
centres pair first (distance in units of the truth box's size, so a large near drone and a small
far one are judged alike).

Boxes are ``(N, 4)`` float ``x1, y1, x2, y2`` in frame pixels, one convention for both sides (the
pipeline's pixel-centre convention: pixel i spans [i - 0.5, i + 0.5]).
"""

from __future__ import annotations

import numpy as np

MARGIN = 0.2  # of the truth box's width / height, on each side
MIN_MARGIN_PX = 2.0


def _as_boxes(b) -> np.ndarray:
    return np.asarray(b, np.float64).reshape(-1, 4)


def centre_hits(boxes, truth, margin: float = MARGIN, min_margin_px: float = MIN_MARGIN_PX) -> np.ndarray:
    """``(N, M)`` bool: box n's centre inside truth box m grown by the margin."""
    b, t = _as_boxes(boxes), _as_boxes(truth)
    cx, cy = (b[:, 0] + b[:, 2]) / 2, (b[:, 1] + b[:, 3]) / 2
    mx = np.maximum(margin * (t[:, 2] - t[:, 0]), min_margin_px)
    my = np.maximum(margin * (t[:, 3] - t[:, 1]), min_margin_px)
    inside_x = (cx[:, None] >= t[None, :, 0] - mx) & (cx[:, None] <= t[None, :, 2] + mx)
    inside_y = (cy[:, None] >= t[None, :, 1] - my) & (cy[:, None] <= t[None, :, 3] + my)
    return inside_x & inside_y


def match_centres(boxes, truth, margin: float = MARGIN, min_margin_px: float = MIN_MARGIN_PX) -> list[tuple[int, int]]:
    """One-to-one ``(box index, truth index)`` pairs by the centre rule (module docstring)."""
    b, t = _as_boxes(boxes), _as_boxes(truth)
    if not len(b) or not len(t):
        return []
    hit = centre_hits(b, t, margin, min_margin_px)
    size = np.maximum(np.stack([t[:, 2] - t[:, 0], t[:, 3] - t[:, 1]], 1), 1e-6)
    d = np.hypot(
        ((b[:, None, 0] + b[:, None, 2]) - (t[None, :, 0] + t[None, :, 2])) / 2 / size[None, :, 0],
        ((b[:, None, 1] + b[:, None, 3]) - (t[None, :, 1] + t[None, :, 3])) / 2 / size[None, :, 1],
    )
    pairs = []
    used_b, used_t = set(), set()
    for n, m in sorted(zip(*np.nonzero(hit)), key=lambda nm: d[nm[0], nm[1]]):
        if n not in used_b and m not in used_t:
            pairs.append((int(n), int(m)))
            used_b.add(n)
            used_t.add(m)
    return pairs


def match_counts(
    boxes, truth, ignore=None, margin: float = MARGIN, min_margin_px: float = MIN_MARGIN_PX
) -> tuple[int, int, int]:
    """``(true positives, misses, false boxes)`` of one frame. ``ignore``: truth boxes that count
    neither way (a neighbour mostly hidden or cut by the image edge): a box on one is no false box,
    and missing one is no miss."""
    b, t = _as_boxes(boxes), _as_boxes(truth)
    pairs = match_centres(b, t, margin, min_margin_px)
    rest = np.ones(len(b), bool)
    rest[[n for n, _ in pairs]] = False
    ig = _as_boxes(ignore if ignore is not None else np.zeros((0, 4)))
    if len(ig) and rest.any():
        rest[rest] = ~centre_hits(b[rest], ig, margin, min_margin_px).any(axis=1)
    return len(pairs), len(t) - len(pairs), int(rest.sum())
