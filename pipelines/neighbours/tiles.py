"""Large frames detected in tiles at the network's own scale (``tile_scale`` of the neighbours
pipeline; docs/neighbours.md, "Large frames: tiles").

A detector sees the frame shrunk to its input, so a frame larger than the footage it learnt from
leaves a small UAV too few pixels. :func:`tile_windows` cuts such a frame into overlapping tiles
of the network input times ``tile_scale``; the detector runs on each and on the whole frame, and
:func:`merge_tiles` joins their boxes into one set in frame pixels.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from .layouts import greedy_keep, iou_matrix

#: one pass's boxes: x1 y1 x2 y2 (N, 4) in frame pixels, scores (N,), class ids (N,), and the tile
#: they come from (x0, y0, x1, y1; None for the whole frame)
Part = tuple[np.ndarray, np.ndarray, np.ndarray, tuple[int, int, int, int] | None]

#: neighbouring tiles overlap by at least this share of a tile's side, so an object up to this
#: share of a tile (128 x 102 px of a 640 x 512 tile) lies whole inside at least one tile
TILE_OVERLAP = 0.2
#: a tile's box this close (px) to one of the tile's inner edges (not the frame's) may be cut off
TILE_EDGE_PX = 2.0
#: the most tiles one frame is cut into (3840x2160 takes 48 at tile_scale 2 with a 320x256 input);
#: a larger frame gets larger tiles, so one frame never costs more than this many inferences
MAX_TILES = 64


def tile_windows(
    width: int, height: int, tile_w: int, tile_h: int, overlap: float = TILE_OVERLAP
) -> list[tuple[int, int, int, int]]:
    """Windows (x0, y0, x1, y1; end exclusive) of at most ``tile_w`` x ``tile_h`` that cover a
    ``width`` x ``height`` frame, spread evenly along each axis with neighbours overlapping by at
    least ``overlap`` of a tile's side; one window along an axis the tile covers whole."""

    def starts(n: int, t: int) -> list[tuple[int, int]]:
        if n <= t:
            return [(0, n)]
        k = int(np.ceil((n - t) / (t * (1.0 - overlap)) - 1e-9)) + 1
        return [(round(i * (n - t) / (k - 1)), round(i * (n - t) / (k - 1)) + t) for i in range(k)]

    rows, cols = starts(int(height), int(tile_h)), starts(int(width), int(tile_w))
    return [(x0, y0, x1, y1) for y0, y1 in rows for x0, x1 in cols]


@lru_cache(maxsize=32)
def plan_tiles(
    width: int, height: int, input_size: tuple[int, int], tile_scale: float
) -> tuple[tuple[int, int, int, int], ...]:
    """The tiles a ``width`` x ``height`` frame is cut into for a network input of ``input_size``
    at ``tile_scale`` (none when the frame fits in one tile or ``tile_scale`` is 0); at most
    MAX_TILES, the tiles growing by a quarter at a time until they fit. Kept per frame size: a
    video asks the same each frame."""
    if tile_scale <= 0:
        return ()
    scale = float(tile_scale)
    while True:
        tw, th = (max(1, round(n * scale)) for n in input_size)
        if width <= tw and height <= th:
            return ()
        wins = tile_windows(width, height, tw, th)
        if len(wins) <= MAX_TILES:
            return tuple(wins)
        scale *= 1.25  # a frame too large for MAX_TILES tiles at this scale gets larger tiles


def merge_tiles(
    parts: list[Part],
    width: int,
    height: int,
    tile: tuple[int, int],
    nms_iou: float,
    max_candidates: int = 300,
    overlap: float = TILE_OVERLAP,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One set of boxes (boxes, scores, class ids) from the whole-frame pass (window None) and the
    tiles' (boxes already in frame pixels). The whole frame contributes only what the tiles cannot
    hold whole (a box wider or taller than the tiles' overlap): a small object is seen better in
    its tile, and the whole frame's box of it, drawn at a few pixels, is loose. A tile's box at one
    of the tile's inner edges may show only part of its object ("cut"): a fragment at least half
    inside a box that is not cut (the object whole, in another tile or in the whole frame) goes,
    and that box takes the fragment's score when it is higher. Then greedy NMS, best score first:
    a box goes when its IoU with a kept box exceeds ``nms_iou``, or when one of the two is a
    fragment and at least half of it lies inside the other. A score threshold applied afterwards
    may therefore keep a whole view that the same threshold applied to the boxes before would not
    have had (its score came from a fragment): compare tiled detections at the threshold they were
    made at."""
    boxes, scores, classes, cut = [], [], [], []
    for b, s, k, win in parts:
        b = np.asarray(b, np.float64).reshape(-1, 4)
        s, k = np.asarray(s, np.float64).reshape(-1), np.asarray(k, np.int64).reshape(-1)
        c = np.zeros(len(b), bool)
        if win is None:
            big = (b[:, 2] - b[:, 0] > overlap * tile[0]) | (b[:, 3] - b[:, 1] > overlap * tile[1])
            b, s, k, c = b[big], s[big], k[big], c[big]
        else:
            x0, y0, x1, y1 = win
            e = TILE_EDGE_PX - 0.5  # box edges lie half a pixel outside the pixel centres
            if x0 > 0:
                c |= b[:, 0] < x0 + e
            if y0 > 0:
                c |= b[:, 1] < y0 + e
            if x1 < width:
                c |= b[:, 2] > x1 - 1 - e
            if y1 < height:
                c |= b[:, 3] > y1 - 1 - e
        boxes.append(b)
        scores.append(s)
        classes.append(k)
        cut.append(c)
    if not boxes:
        return np.zeros((0, 4)), np.zeros(0), np.zeros(0, np.int64)
    b, s, k, c = (np.concatenate(x) for x in (boxes, scores, classes, cut))
    order = np.lexsort((np.arange(len(s)), -s))[:max_candidates]  # as one pass hands to NMS
    b, s, k, c = b[order], s[order], k[order], c[order]
    inside = _inside(b)  # [i, j]: at least half of box i lies inside box j
    # a fragment seen whole elsewhere: its score goes to the best whole view of it, the fragment goes
    whole = inside & c[:, None] & ~c[None, :]
    drop = whole.any(axis=1)
    for i in np.flatnonzero(drop):
        j = int(np.flatnonzero(whole[i])[0])  # the best whole view (sorted by score)
        s[j] = max(s[j], s[i])
    b, s, k, c, inside = b[~drop], s[~drop], k[~drop], c[~drop], inside[~drop][:, ~drop]
    order = np.lexsort((np.arange(len(s)), -s))
    b, s, k, c, inside = b[order], s[order], k[order], c[order], inside[order][:, order]
    # then NMS, where a remaining fragment is also the same object as a box it lies half inside
    same = (iou_matrix(b, b) > nms_iou) | (inside & c[:, None]) | (inside.T & c[None, :])
    keep = greedy_keep(same)
    return b[keep], s[keep], k[keep]


def _inside(b: np.ndarray) -> np.ndarray:
    """[i, j]: whether at least half of box i's area lies inside box j (x1 y1 x2 y2 rows)."""
    x1 = np.maximum(b[:, None, 0], b[None, :, 0])
    y1 = np.maximum(b[:, None, 1], b[None, :, 1])
    x2 = np.minimum(b[:, None, 2], b[None, :, 2])
    y2 = np.minimum(b[:, None, 3], b[None, :, 3])
    inter = np.clip(x2 - x1, 0, None) * np.clip(y2 - y1, 0, None)
    area = np.clip(b[:, 2] - b[:, 0], 1e-9, None) * np.clip(b[:, 3] - b[:, 1], 1e-9, None)
    out = inter / area[:, None] >= 0.5
    np.fill_diagonal(out, False)
    return out
