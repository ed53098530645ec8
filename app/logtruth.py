"""A run against its flight log: the automatic telemetry offset (a first pass over the video) and
the per-frame truth beside the estimate (CSV cells, the summary line). The figures themselves are
computed by :mod:`uavtune.io.truth`.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from uavtune.errors import UserError
from uavtune.io.truth import OffsetFit, error_summary, estimate_offset, truth_rows

#: the truth cells appended to a CSV row (after the family's own columns)
TRUTH_COLUMNS = (
    "truth_t_s",
    "truth_speed_mps",
    "truth_vx_mps",
    "truth_vy_mps",
    "truth_vn_mps",
    "truth_ve_mps",
    "truth_altitude_m",
)
_KEYS = ("t_log_s", "speed_mps", "vx_mps", "vy_mps", "vn_mps", "ve_mps", "altitude_m")


def has_log_truth(sess) -> bool:
    tel = getattr(sess, "telemetry", None)
    return tel is not None and getattr(tel, "kind", "csv") != "csv" and tel.has_velocity


def auto_offset(sess, family, progress=None) -> OffsetFit:
    """Run the pipeline once at a height of 1 m (its speed is then the ground's angular rate,
    speed / height, 1/s), correlate that with the log's and set the telemetry's offset."""
    tel = sess.telemetry
    if family.truth_primary != "speed_mps":
        raise UserError(f"--telemetry-offset auto: pipeline {sess.pipeline_name} estimates no speed to correlate")
    pre = dataclasses.replace(sess, telemetry=None, altitude=1.0)
    pipe = pre.make_pipeline()
    ts, rate = [], []
    for frame in pre.frames():
        res = pipe.step(frame)
        _, v = family.primary(res)
        ts.append(frame.t)
        rate.append(math.nan if v is None else float(v))
        if progress is not None:
            progress.update()
    if not ts:
        raise UserError(f"{sess.inputs.source}: no frame could be decoded")
    dt = frame_interval(sess, ts)
    # an estimate is the mean velocity since the previous frame: it belongs half a frame earlier
    fit = estimate_offset(tel, np.array(ts) - dt / 2.0, np.array(rate), dt)
    tel.offset_s = fit.lag_s
    tel.check_covers(0.0, ts[-1])
    return fit


def sample_truth(sess, key: str) -> dict[int, float]:
    """Frame -> the truth value ``key`` of a bundled sample (its truth.csv), else empty."""
    from uavtune.session import load_truth

    return {i: row[key] for i, row in load_truth(sess.inputs.source or "").items() if key in row}


def frame_interval(sess, ts=None) -> float:
    fps = getattr(sess.source, "fps", None)
    if fps:
        return 1.0 / fps
    if ts is not None and len(ts) > 1:
        return float(np.median(np.diff(ts)))
    return 0.0


class TruthLog:
    """Collects the estimate and the log's truth per frame; gives the CSV cells and the summary.

    A frame's estimate is the mean velocity since the previous frame, so its truth is read at the
    middle of that interval (half a frame before the frame's time; ``truth_t_s`` is that log time)."""

    def __init__(self, sess, family):
        self.sess, self.family = sess, family
        self.half = frame_interval(sess) / 2.0
        self.enabled = has_log_truth(sess) and family.truth_primary is not None
        #: a bundled sample's own truth per frame (its truth.csv), summarised the same way
        self.sample = {} if self.enabled or family.truth_primary is None else sample_truth(sess, family.truth_primary)
        self.est: list[float] = []
        self.truth: list[float] = []
        self._last_t: float | None = None
        self._last: dict[str, float] = {}

    def _rows(self, frame_t: float) -> dict[str, float]:
        """The log's truth for the frame at video time ``frame_t``, interpolated once per frame:
        the summary (:meth:`add`) and the CSV cells (:meth:`cells`) of a frame share it."""
        if self._last_t != frame_t:
            rows = truth_rows(self.sess.telemetry, np.array([frame_t - self.half]))
            self._last = {k: float(v[0]) for k, v in rows.items()}
            self._last_t = frame_t
        return self._last

    def cells(self, frame_t: float) -> list[str]:
        from uavtune.io.csvnum import num

        rows = self._rows(frame_t)
        out = []
        for k in _KEYS:
            v = rows.get(k)
            out.append("" if v is None or not np.isfinite(v) else num(v))
        return out

    @property
    def summarised(self) -> bool:
        return self.enabled or bool(self.sample)

    def add(self, frame, res) -> None:
        if not self.summarised:
            return
        _, v = self.family.primary(res)
        self.est.append(math.nan if v is None else float(v))
        if self.enabled:
            self.truth.append(self._rows(frame.t).get(self.family.truth_primary, math.nan))
        else:
            self.truth.append(self.sample.get(frame.index, math.nan))

    def summary(self) -> str:
        if not self.enabled:
            s = error_summary(np.array(self.est), np.array(self.truth))
            return s.describe(f"against {self.sess.inputs.source}'s truth")
        tel = self.sess.telemetry
        name = tel.path.replace("\\", "/").rsplit("/", 1)[-1]
        s = error_summary(np.array(self.est), np.array(self.truth))
        return s.describe(f"against {name} (offset {tel.offset_s:.3f} s)")
