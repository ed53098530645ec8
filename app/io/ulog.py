"""PX4 ULog flight logs (``.ulg``) via ``pyulog``.

Read: ``vehicle_local_position`` (x, y = north, east from the local origin; vx, vy = velocity
north, east; z down; ``dist_bottom`` the height above the ground from the range finder or terrain
estimator), ``distance_sensor`` (``current_distance`` of the first instance facing down, its valid readings),
``vehicle_attitude`` (quaternion -> roll, pitch, yaw), ``vehicle_gps_position`` (latitude,
longitude; velocity north, east when the local position has none).

Height (``altitude_m``), the first the log has: ``distance_sensor.current_distance``; else
``vehicle_local_position.dist_bottom`` while ``dist_bottom_valid`` (for most of the log); else
``-z``, the height above the local origin (home). The table's ``height_ref`` says which.

Time: seconds since the log's first timestamp (``ULog.start_timestamp``), the clock
``--telemetry-offset`` refers to. The table's samples are those of ``vehicle_local_position``
(else of ``vehicle_attitude``); the other topics are interpolated to them (yaw on the circle).
"""

from __future__ import annotations

import math
import os

import numpy as np

from uavtune.errors import UserError
from uavtune.io.telemetry import TelemetryTable, in_time_order, quiet_prints

TOPICS = ["vehicle_local_position", "vehicle_attitude", "vehicle_gps_position", "distance_sensor"]


def _topic(ulog, name: str):
    for d in ulog.data_list:
        if d.name == name and d.multi_id == 0 and len(d.data.get("timestamp", ())) > 0:
            return d.data
    return None


ROTATION_DOWNWARD_FACING = 25  # distance_sensor.orientation of a range finder looking down (MAV_SENSOR_ORIENTATION)


def downward_range(instances) -> dict | None:
    """The records of the first ``distance_sensor`` instance (``(multi_id, data)`` pairs, in
    multi-id order) that faces down, with only its valid readings: ``orientation`` 25 (an instance
    without the field is taken as facing down), ``signal_quality`` not 0 (0 = invalid, -1 =
    unknown) and ``current_distance`` within its ``min_distance`` .. ``max_distance``. A forward
    or upward range finder measures no height. None when no instance has two valid readings."""
    for _, d in sorted(instances, key=lambda x: x[0]):
        if "current_distance" not in d or len(d.get("timestamp", ())) == 0:
            continue
        if "orientation" in d and np.mean(np.asarray(d["orientation"]) == ROTATION_DOWNWARD_FACING) < 0.5:
            continue
        dist = np.asarray(d["current_distance"], np.float64)
        ok = np.isfinite(dist) & (dist >= 0.0)
        if "signal_quality" in d:
            ok &= np.asarray(d["signal_quality"]) != 0
        if "min_distance" in d and "max_distance" in d:
            lo, hi = np.asarray(d["min_distance"], np.float64), np.asarray(d["max_distance"], np.float64)
            ok &= (dist >= lo) & ((dist <= hi) | ~(hi > 0))
        if ok.sum() >= 2:
            return {k: np.asarray(v)[ok] for k, v in d.items()}
    return None


def quat_to_euler_deg(w, x, y, z) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Hamilton quaternion (body to NED) -> roll, pitch, yaw in degrees (ZYX, aerospace)."""
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.degrees(roll), np.degrees(pitch), np.degrees(yaw)


def from_ulog(path: str | os.PathLike) -> TelemetryTable:
    where = os.fspath(path)
    try:
        from pyulog import ULog
    except ImportError:  # pragma: no cover - a dependency of the package
        raise UserError(f"{where}: reading PX4 ULog needs the pyulog package (pip install pyulog)") from None
    try:
        # pyulog prints what it finds wrong: kept off the terminal (the notes say it)
        with quiet_prints():
            ulog = ULog(where, TOPICS, disable_str_exceptions=True)
    except FileNotFoundError:
        raise UserError(f"{where}: no such telemetry file") from None
    except Exception as e:  # pyulog raises plain exceptions on damaged files
        raise UserError(f"{where}: not a readable PX4 ULog ({type(e).__name__}: {e})") from None
    t0 = ulog.start_timestamp
    lp, att = _topic(ulog, "vehicle_local_position"), _topic(ulog, "vehicle_attitude")
    gps = _topic(ulog, "vehicle_gps_position")
    rng = downward_range([(d.multi_id, d.data) for d in ulog.data_list if d.name == "distance_sensor"])
    base = lp if lp is not None else att
    if base is None:
        raise UserError(f"{where}: the ULog has neither vehicle_local_position nor vehicle_attitude records")
    t_all = (base["timestamp"].astype(np.float64) - t0) / 1e6
    keep = in_time_order(t_all)  # a record out of time order (a damaged or repeated block) is skipped
    t = t_all[keep]
    cols: dict[str, np.ndarray] = {}
    notes: list[str] = []
    if len(keep) < len(t_all):
        name = "vehicle_local_position" if lp is not None else "vehicle_attitude"
        notes.append(f"{len(t_all) - len(keep)} of {len(t_all)} {name} records out of time order skipped")

    def on_base(d, key):
        tt = (d["timestamp"].astype(np.float64) - t0) / 1e6
        order = in_time_order(tt)
        return np.interp(t, tt[order], d[key].astype(np.float64)[order])

    height_ref = "none: the log has no vehicle_local_position and no distance_sensor"
    if rng is not None and "current_distance" in rng:
        cols["altitude_m"] = on_base(rng, "current_distance")
        height_ref = "above the ground: distance_sensor.current_distance (range finder)"
    elif lp is not None:
        valid = lp.get("dist_bottom_valid")
        if "dist_bottom" in lp and valid is not None and np.mean(valid[keep] > 0) >= 0.5:
            cols["altitude_m"] = lp["dist_bottom"].astype(np.float64)[keep]
            height_ref = "above the ground: vehicle_local_position.dist_bottom"
        elif "z" in lp:
            cols["altitude_m"] = -lp["z"].astype(np.float64)[keep]
            height_ref = "above home: -vehicle_local_position.z (the local origin)"
    if att is not None and all(f"q[{i}]" in att for i in range(4)):
        tt = (att["timestamp"].astype(np.float64) - t0) / 1e6
        order = in_time_order(tt)
        q = [att[f"q[{i}]"].astype(np.float64)[order] for i in range(4)]
        r, p, y = quat_to_euler_deg(*q)
        cols["roll_deg"] = np.interp(t, tt[order], r)
        cols["pitch_deg"] = np.interp(t, tt[order], p)
        yu = np.degrees(np.unwrap(np.radians(y)))
        cols["yaw_deg"] = (np.interp(t, tt[order], yu) + 180.0) % 360.0 - 180.0
    if lp is not None and "vx" in lp and "vy" in lp:
        ok = lp.get("v_xy_valid")
        if ok is None or np.mean(ok[keep] > 0) >= 0.5:
            cols["vn_mps"] = lp["vx"].astype(np.float64)[keep]
            cols["ve_mps"] = lp["vy"].astype(np.float64)[keep]
            cols["north_m"] = lp["x"].astype(np.float64)[keep]
            cols["east_m"] = lp["y"].astype(np.float64)[keep]
        else:
            notes.append("vehicle_local_position's horizontal velocity is not valid (no position fix)")
    if gps is not None:
        if "lat" in gps and "lon" in gps:
            cols["lat_deg"] = on_base(gps, "lat") * 1e-7
            cols["lon_deg"] = on_base(gps, "lon") * 1e-7
        elif "latitude_deg" in gps:
            cols["lat_deg"] = on_base(gps, "latitude_deg")
            cols["lon_deg"] = on_base(gps, "longitude_deg")
        if "vn_mps" not in cols and "vel_n_m_s" in gps and "vel_e_m_s" in gps:
            fix = gps.get("fix_type")
            if fix is None or np.mean(fix >= 3) >= 0.5:
                cols["vn_mps"] = on_base(gps, "vel_n_m_s")
                cols["ve_mps"] = on_base(gps, "vel_e_m_s")
                notes.append("velocity from vehicle_gps_position")
    for k, v in list(cols.items()):
        if not np.isfinite(v).all():
            ok = np.isfinite(v)
            if not ok.any():
                del cols[k]
                continue
            cols[k] = np.interp(t, t[ok], v[ok])
            notes.append(f"{k}: {int((~ok).sum())} non-finite samples interpolated")
    if getattr(ulog, "file_corruption", False):
        notes.append(
            f"the file is damaged or cut short: unreadable bytes skipped, records read up to log time {t[-1]:.2f} s"
        )
    if ulog.dropouts:
        lost = sum(d.duration for d in ulog.dropouts) / 1000.0
        notes.append(f"{len(ulog.dropouts)} logging dropout(s), {lost:.2f} s lost")
    if not math.isfinite(t[-1]) or len(t) < 2:
        raise UserError(f"{where}: fewer than two usable records in the ULog")
    tab = TelemetryTable(where, t, cols)
    tab.kind, tab.height_ref, tab.notes = "ulog", height_ref, notes
    return tab
