"""What both ground-speed methods share: the result type and the pixels-to-metres step.

Geometry (nadir camera, pinhole model). A ground point G seen from camera centre C at height h
with yaw R projects to  p - c = (f/h) R^T (G - C)  in ideal (undistorted) pixels. For two frames
the scene motion is therefore a similarity about the principal point c:

    p_i - c = (h_{i-1}/h_i) R_i^T R_{i-1} (p_{i-1} - c) + t,    t = -(f/h_i) R_i^T (C_i - C_{i-1})

so the translation *at the principal point* of the fitted similarity gives the vehicle's
displacement in the current image axes, free of the yaw rotation and of the altitude change:
d = -t h_i / f. Velocity is d / Δt. (§2.2 of Kochan, Ważny and Falkowski, "The concept of
determining ground speed with limited access to GNSS signal on UAV", writes V = Δ·t_h; multiplying
a displacement by a time is dimensionally wrong: velocity is displacement divided by the time
between the frames.)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


@dataclass
class GroundSpeedResult:
    frame: int
    t_s: float
    vx_mps: float | None = None  # vehicle velocity along image +x (right)
    vy_mps: float | None = None  # vehicle velocity along image +y (down)
    quality: int = 0  # 0..255, PX4Flow style: share of valid flow vectors
    n_points: int = 0  # points (or regions) supporting the estimate
    flow_px: tuple[float, float] | None = None  # scene translation at the principal point, px/frame (input pixels)
    rotation_deg: float | None = None  # scene rotation between the frames (= -yaw change)
    scale: float | None = None  # h_prev / h_cur
    yaw_rate_dps: float | None = None
    climb_mps: float | None = None
    altitude_m: float | None = None
    dt_s: float | None = None
    canny_thresholds: tuple[float, float] | None = None  # edges: the low / high thresholds applied to this frame
    # pixel geometry for overlays, in input-image pixels (distorted, as seen)
    points: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), np.float32))  # current tracked points
    prev_points: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), np.float32))  # their previous positions
    inliers: np.ndarray = field(default_factory=lambda: np.zeros((0,), bool))
    lost: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), np.float32))  # previous positions of lost points
    track_ids: np.ndarray = field(default_factory=lambda: np.zeros((0,), np.int64))
    tails: list[np.ndarray] = field(
        default_factory=list
    )  # tails[k]: last positions of track_ids[k], ending at points[k]
    regions: np.ndarray = field(default_factory=lambda: np.zeros((0, 4), np.float32))  # edges: x,y,w,h boxes
    matches: np.ndarray = field(
        default_factory=lambda: np.zeros((0, 4), np.float32)
    )  # edges: x0,y0,x1,y1 of matched pairs
    timings_ms: dict[str, float] = field(default_factory=dict)
    intermediates: dict[str, np.ndarray] = field(default_factory=dict)
    note: str = ""  # why there is no estimate, when there is none

    @property
    def ok(self) -> bool:
        return self.vx_mps is not None and self.vy_mps is not None

    @property
    def speed_mps(self) -> float | None:
        return None if not self.ok else math.hypot(self.vx_mps, self.vy_mps)

    @property
    def heading_deg(self) -> float | None:
        """atan2(vx, -vy): 0 = image-up (forward), 90 = right, in (-180, 180]."""
        return None if not self.ok else math.degrees(math.atan2(self.vx_mps, -self.vy_mps))


def velocity_from_translation(t_px: np.ndarray, f_px: float, altitude_m: float, dt_s: float) -> tuple[float, float]:
    """Scene translation at the principal point (ideal pixels, focal ``f_px``) -> vehicle velocity."""
    d = -np.asarray(t_px, dtype=np.float64) * (altitude_m / f_px)
    return float(d[0] / dt_s), float(d[1] / dt_s)


def quality_0_255(valid: int, total: int) -> int:
    """PX4Flow's quality: the share of flow vectors that passed the checks, scaled to 0..255."""
    if total <= 0:
        return 0
    return int(round(255.0 * min(1.0, valid / total)))


def lsq_similarity(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Least-squares similarity b ~ [[p, -q], [q, p]] a + t (rotation + uniform scale), as a 2x3 matrix."""
    ma, mb = a.mean(0), b.mean(0)
    a0, b0 = a - ma, b - mb
    den = float((a0 * a0).sum())
    if den <= 0.0:
        pp, qq = 1.0, 0.0
    else:
        pp = float((a0 * b0).sum()) / den
        qq = float((a0[:, 0] * b0[:, 1] - a0[:, 1] * b0[:, 0]).sum()) / den
    R = np.array([[pp, -qq], [qq, pp]])
    return np.column_stack((R, mb - R @ ma))


def _int_list(ids) -> list[int]:
    return ids.astype(np.int64, copy=False).tolist() if isinstance(ids, np.ndarray) else [int(i) for i in ids]


class Tails(list):
    """``GroundSpeedResult.tails`` as TailStore hands them out: a list of (k x 2) float32 arrays
    (views into ``block``, N x width x 2, oldest first; ``counts[k]`` positions are valid in row
    k), so that a consumer can take them all at once instead of array by array (the recorder
    does, uavtune.record.columns ``deferred_strips``). ``block`` and ``counts`` describe the list as
    handed out: code that edits the list in place must pass on a plain list instead."""

    block: np.ndarray
    counts: np.ndarray


class TailStore:
    """The last ``width`` positions of every live track, for the overlay's tails.

    One float32 block (rows x width x 2) with a row per track id and a count per row, instead of
    a deque of Python tuples per track: the tails of ~200 tracks cost 2.65 ms per 960x540
    groundspeed.corners step that way (step time at tail_length 12 minus at 0, medians of
    interleaved runs; ~20 % of the step), 0.66 ms this way.
    A row's positions are kept oldest first from column 0; a full row shifts left by one."""

    def __init__(self, width: int = 1):
        self.width = max(1, int(width))
        self._buf = np.zeros((64, self.width, 2), np.float32)
        self._n = np.zeros(64, np.int64)
        self._row: dict[int, int] = {}
        self._free: list[int] = list(range(63, -1, -1))

    def __len__(self) -> int:
        return len(self._row)

    def __contains__(self, track_id: int) -> bool:
        return int(track_id) in self._row

    def set_width(self, width: int) -> None:
        """Keep the last ``width`` positions of every track from now on (the newest ones stay)."""
        width = max(1, int(width))
        if width == self.width:
            return
        new = np.zeros((len(self._buf), width, 2), np.float32)
        for r in self._row.values():
            n = int(self._n[r])
            m = min(n, width)
            new[r, :m] = self._buf[r, n - m : n]
            self._n[r] = m
        self._buf, self.width = new, width

    def _rows_for(self, ids: list[int]) -> np.ndarray:
        """The rows of ``ids``, a new row for a new id."""
        get = self._row.get
        rows = [get(i) for i in ids]
        if None in rows:
            for k, r in enumerate(rows):
                if r is None:
                    if not self._free:
                        self._grow()
                    r = rows[k] = self._row[ids[k]] = self._free.pop()
                    self._n[r] = 0
        return np.array(rows, np.int64)

    def _grow(self) -> None:
        old = len(self._buf)
        self._buf = np.concatenate([self._buf, np.zeros_like(self._buf)])
        self._n = np.concatenate([self._n, np.zeros(old, np.int64)])
        self._free.extend(range(2 * old - 1, old - 1, -1))

    def append(self, ids, xy) -> None:
        """Add position ``xy[k]`` (N x 2) to track ``ids[k]``'s tail (a new id starts one)."""
        ids = _int_list(ids)
        if not ids:
            return
        rows = self._rows_for(ids)
        n = self._n[rows]
        full = rows[n >= self.width]
        if len(full):
            self._buf[full, :-1] = self._buf[full, 1:]
        col = np.minimum(n, self.width - 1)
        self._buf[rows, col] = np.asarray(xy, np.float32).reshape(-1, 2)
        self._n[rows] = col + 1

    def tails(self, ids) -> Tails:
        """The tails of ``ids`` (each k x 2 float32, oldest first; empty for an unknown id): views
        into one copy made here, so they do not change when the store does."""
        get = self._row.get
        rows = np.array([get(i, -1) for i in _int_list(ids)], np.int64)
        known = rows >= 0
        safe = np.where(known, rows, 0)
        block = self._buf[safe]
        counts = np.where(known, self._n[safe], 0)
        out = Tails(block[k, :c] for k, c in enumerate(counts.tolist()))
        out.block, out.counts = block, counts
        return out

    def missing(self, ids) -> list[int]:
        """The positions k of the ``ids[k]`` that have no tail."""
        row = self._row
        return [k for k, i in enumerate(_int_list(ids)) if i not in row]

    def keep_only(self, ids) -> None:
        """Forget every track not in ``ids``."""
        alive = set(_int_list(ids))
        for i in [i for i in self._row if i not in alive]:
            r = self._row.pop(i)
            self._n[r] = 0
            self._free.append(r)
