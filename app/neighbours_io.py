"""CSV rows of the ``neighbours`` pipeline (DESIGN.md's columns), one row per UAV in view.

``u_px, v_px`` are the box centre and ``w_px, h_px`` its size in frame pixels; ``x_m, y_m, z_m``
the position in the observer's body frame (X forward, Y left, Z up) and ``range_m`` the distance
from the camera. Tracks held after a miss (``seen`` False, kept until ``lost_timeout_s``) are not
written: a row is an observation of that frame. A frame without a UAV writes no row.
"""
from __future__ import annotations

import math
from typing import Any

NEIGHBOURS_COLUMNS = ["frame", "t_s", "track_id", "x_m", "y_m", "z_m", "range_m", "confidence",
                      "u_px", "v_px", "w_px", "h_px"]


def _num(x: Any, digits: int = 6) -> str:
    """A number as csvout writes them (empty when missing or not finite, trailing zeros cut).
    Kept here rather than imported so that app.csvout can import this module."""
    if x is None:
        return ""
    x = float(x)
    if not math.isfinite(x):
        return ""
    s = f"{x:.{digits}f}"
    s = s.rstrip("0").rstrip(".") if "." in s else s
    return "0" if s in ("-0", "") else s


def neighbours_rows(result: Any) -> list[list[str]]:
    rows = []
    for tr in sorted((t for t in result.tracks if t.seen), key=lambda t: t.track_id):
        x, y, z = tr.xyz_m
        rows.append([str(result.frame), _num(result.t_s), str(int(tr.track_id)), _num(x, 4), _num(y, 4), _num(z, 4),
                     _num(tr.range_m, 4), _num(tr.confidence, 4), _num(tr.u_px, 3), _num(tr.v_px, 3),
                     _num(tr.w_px, 3), _num(tr.h_px, 3)])
    return rows
