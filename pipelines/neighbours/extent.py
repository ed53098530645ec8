"""The UAV's own outline inside a detector's box, for ranging (``range_from = extent``).

§4.3 reads the distance from the box width, d = f L / l, so a box twice as wide as the UAV halves
its range. Detectors trained on loosely drawn labels draw loose boxes: the drone-detection data
set of Svanström, Alonso-Fernandez and Englund labels a drone of 8 px with a box of about 28, and
a detector learns to do the same. Against a plain background (sky, cloud, haze) the UAV's own
outline is plain to see: :func:`object_extent` finds it by its contrast with the ring of pixels
around the box, and the range is read from its width instead.

How: a window 1.4 times the box around its centre; its outermost 2-px ring is the background
(median colour, and the median absolute deviation as its noise, per channel). A pixel is the
object when it differs from that colour by more than ``contrast`` times the noise (and at least
:data:`MIN_STEP` grey levels) in any channel; the connected parts that reach into the central
half of the box are the UAV, and the outline their bounding box. Nothing is returned (the box
stays what the range is read from) where the ring is not a plain, bright background: its noise
over :data:`MAX_BACKGROUND` grey levels (terrain, trees, buildings: the outline of a UAV cannot be
told from the texture there), more than 5 % of it as far from its colour as the object, or its
mean under :data:`MIN_BRIGHTNESS` (a dark field, against which a UAV's thin arms and rotors are
too faint to keep); and where the outline is implausible for the box, under a fifth or over 1.15
times its width. A track uses its outlines through :class:`ExtentMemory`.

Measured on generated formation scenes with their true extents (``uavtune bench neighbours``;
docs/neighbours.md): against the sky the outline's width is within about 1 % of the truth
(median), from the detector's box as from a box two to four times too wide.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

#: the window around the box the background ring is taken from, times the box's size
GROW = 1.4
#: the ring's width, px (of the window as looked at)
RING_PX = 2
#: the window's longer side is looked at with at most this many px
MAX_WINDOW_PX = 96
#: the ring's noise (median absolute deviation, grey levels, scaled to a standard deviation) up to
#: which the background counts as plain; sky in compressed video is 1-3, generated sky with its
#: sensor noise about 10, terrain and trees 14 and more
MAX_BACKGROUND = 12.0
#: the background's mean level (0-255) from which up the outline is looked for: sky, cloud, haze
#: and snow, against which a UAV stands out whole; against darker fields its thin arms and rotors
#: are too faint to be kept (on generated fields the outlines came out narrower than the UAV)
MIN_BRIGHTNESS = 120.0
#: the smallest difference from the background that counts as the object, grey levels
MIN_STEP = 8.0
#: the share of the ring that may differ from its colour as much as the object does
RING_OUTLIERS = 0.05
#: the outline's width, times the box's, that is taken as the UAV's
WIDTH_RANGE = (0.2, 1.15)


def _median(a: np.ndarray) -> np.ndarray:
    """np.median(a, axis=1), the same values, without its overhead (a: channels x pixels)."""
    n = a.shape[1]
    lo, hi = (n - 1) // 2, n // 2
    s = np.partition(a, (lo, hi), axis=1)
    return (s[:, lo] + s[:, hi]) * np.float32(0.5)


def object_extent(image: np.ndarray, box, contrast: float = 5.0) -> tuple[float, float, float, float] | None:
    """The UAV's outline (x1, y1, x2, y2, frame pixels, pixel edges as the box's) inside ``box``
    in ``image`` (BGR or grey uint8), or None where the background around it is not plain or the
    outline is implausible (see the module docstring)."""
    return outline(image, box, contrast)[0]


def outline(image: np.ndarray, box, contrast: float = 5.0) -> tuple[tuple[float, float, float, float] | None, bool]:
    """:func:`object_extent`'s outline (or None), and whether the background around the box was
    plain and bright enough to look for one: a None on such a background is a faint frame or an
    outline cut short, not a UAV against texture."""
    H, W = image.shape[:2]
    x1, y1, x2, y2 = (float(v) for v in box)
    w, h = x2 - x1, y2 - y1
    if not (w > 0 and h > 0 and math.isfinite(x1 + y1 + x2 + y2)):
        return None, False
    cx, cy = 0.5 * (x1 + x2), 0.5 * (y1 + y2)
    hw, hh = max(0.5 * GROW * w, 4.0), max(0.5 * GROW * h, 4.0)
    X1, Y1 = max(0, math.floor(cx - hw)), max(0, math.floor(cy - hh))
    X2, Y2 = min(W, math.ceil(cx + hw)), min(H, math.ceil(cy + hh))
    if X2 - X1 < 3 * RING_PX or Y2 - Y1 < 3 * RING_PX:
        return None, False
    p = image[Y1:Y2, X1:X2]
    if p.dtype != np.uint8:
        p = np.clip(p, 0, 255).astype(np.uint8)
    # a large window is looked at shrunk (area average) to at most MAX_WINDOW_PX: a near UAV's
    # outline to within a few tenths of a percent, at a fixed cost
    k = min(1.0, MAX_WINDOW_PX / max(X2 - X1, Y2 - Y1))
    if k < 1.0:
        p = cv2.resize(p, (max(1, round(k * (X2 - X1))), max(1, round(k * (Y2 - Y1)))), interpolation=cv2.INTER_AREA)
    sx, sy = (X2 - X1) / p.shape[1], (Y2 - Y1) / p.shape[0]  # frame px per window px
    if p.ndim == 2:
        p = p[..., None]
    R, C = RING_PX, p.shape[2]
    # the ring's pixels, a row per channel (their order does not matter to the medians and the share)
    ring = np.concatenate([x.reshape(-1, C) for x in (p[:R], p[-R:], p[R:-R, :R], p[R:-R, -R:])])
    r = np.ascontiguousarray(ring.T, dtype=np.float32)
    bg = _median(r)
    noise = float((1.4826 * _median(np.abs(r - bg[:, None]))).max())
    if noise > MAX_BACKGROUND or float(bg.mean()) < MIN_BRIGHTNESS:
        return None, False
    # the object: the pixels differing from the background by more than the step in any channel.
    # The pixels are integers and bg a multiple of 1/2, so |p - bg| <= step (in float32, the step
    # rounded to it) is exactly ceil(bg - step) <= p <= floor(bg + step)
    step = float(np.float32(max(contrast * noise, MIN_STEP)))
    lo = tuple(float(math.ceil(float(c) - step)) for c in bg)
    hi = tuple(float(math.floor(float(c) + step)) for c in bg)
    on = cv2.inRange(p if C > 1 else p[..., 0], lo, hi) == 0
    n_ring = int(on[:R].sum()) + int(on[-R:].sum()) + int(on[R:-R, :R].sum()) + int(on[R:-R, -R:].sum())
    if n_ring / r.shape[1] > RING_OUTLIERS:
        return None, False
    n, _, st, _ = cv2.connectedComponentsWithStats(on.view(np.uint8), connectivity=8)
    # the parts that reach into the central half of the box
    ix1, ix2 = (cx - 0.25 * w - X1) / sx, (cx + 0.25 * w - X1) / sx
    iy1, iy2 = (cy - 0.25 * h - Y1) / sy, (cy + 0.25 * h - Y1) / sy
    a = st[1:n]
    a = a[(a[:, 0] <= ix2) & (a[:, 0] + a[:, 2] >= ix1) & (a[:, 1] <= iy2) & (a[:, 1] + a[:, 3] >= iy1)]
    if not len(a):
        return None, True
    ex1, ey1 = X1 + int(a[:, 0].min()) * sx - 0.5, Y1 + int(a[:, 1].min()) * sy - 0.5
    ex2, ey2 = X1 + int((a[:, 0] + a[:, 2]).max()) * sx - 0.5, Y1 + int((a[:, 1] + a[:, 3]).max()) * sy - 0.5
    if not WIDTH_RANGE[0] * w <= ex2 - ex1 <= WIDTH_RANGE[1] * w:
        return None, True
    return (float(ex1), float(ey1), float(ex2), float(ey2)), True


#: the outlines a track remembers (their width over the box's), the newest kept
MEMORY = 15
#: a track's range is read from its outlines once it has this many: one outline that misses half
#: the UAV (a light arm against a light sky) does not set its range
MIN_OUTLINES = 3
#: ... and only while its outline was found on at least this share of its last :data:`RECENT` frames
#: in view: a UAV against terrain, where an outline is found now and then and is then mostly a
#: part of it, keeps the box
FOUND_SHARE = 0.5
RECENT = 10


class ExtentMemory:
    """Per track, the width of its UAV's outline over its box's width in the frames where the
    outline was found (the newest :data:`MEMORY`), and whether it was found in its last
    :data:`RECENT` frames in view that tell (a frame against a plain, bright background without an
    outline, a faint frame or an outline cut short, tells neither way; a frame against texture or a
    dark field counts as not found). Once a track has :data:`MIN_OUTLINES` outlines and found one in
    at least :data:`FOUND_SHARE` of those frames, its range is read from its box times their median,
    with an outline in this frame or without (the UAV crossing the tree line, a faint frame): the
    range does not jump by the box's looseness from frame to frame, nor follow one outline gone
    wrong; otherwise from the box. A track that goes over the ground goes back to its box within a
    few frames; one against the sky that only now and then loses its outline keeps it (counting
    those frames as not found made the range of the validation clips go back and forth between
    outline and box 68 times, 42 this way, with the same or smaller errors on the benchmark's scenes)."""

    def __init__(self) -> None:
        self._ratios: dict[int, list[float]] = {}
        self._found: dict[int, list[bool]] = {}

    def width(self, track_id: int, box, extent, seen: bool = True, plain: bool = False) -> tuple[float, bool]:
        """The width to read track ``track_id``'s range from this frame and whether it comes from
        its outlines; ``extent``: this frame's outline, None where none was found; ``seen``: the
        track was detected in this frame (a track held through a miss counts no frame); ``plain``:
        the background was plain and bright (:func:`outline`), so a None there counts no frame."""
        w = float(box[2]) - float(box[0])
        r = self._ratios.setdefault(int(track_id), [])
        f = self._found.setdefault(int(track_id), [])
        if seen and (extent is not None or not plain):
            f.append(extent is not None)
            del f[:-RECENT]
        if extent is not None and w > 0:
            r.append((extent[2] - extent[0]) / w)
            del r[:-MEMORY]
        if len(r) >= MIN_OUTLINES and f and sum(f) >= FOUND_SHARE * len(f):
            return w * float(np.median(r)), True
        return w, False

    def keep(self, track_ids) -> None:
        """Forget the tracks not among ``track_ids`` (ended)."""
        ids = {int(i) for i in track_ids}
        for k in [k for k in self._ratios if k not in ids]:
            del self._ratios[k]
            self._found.pop(k, None)
