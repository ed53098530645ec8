"""ArduPilot flight logs via ``pymavlink`` (the ``ardupilot`` extra): DataFlash ``.bin`` (binary) or
``.log`` (text), and MAVLink telemetry logs ``.tlog``.

DataFlash messages read: ``GPS`` (Lat, Lng in degrees; Spd m/s and GCrs degrees -> velocity
north / east), ``ATT`` (Roll, Pitch, Yaw degrees), ``RFND`` (Dist m, the range finder), ``CTUN``
(Alt m, above home), ``BARO`` (Alt m, above the boot-time pressure). Time: ``TimeUS`` / 1e6,
seconds since boot.

MAVLink messages read: ``GLOBAL_POSITION_INT`` (lat, lon 1e-7 deg; relative_alt mm above home;
vx, vy cm/s north, east), ``ATTITUDE`` (roll, pitch, yaw rad), ``DISTANCE_SENSOR`` facing down
(current_distance cm). Time: ``time_boot_ms`` / 1000.

Height, the first the log has: the range finder (above the ground), else CTUN.Alt /
relative_alt (above home), else BARO.Alt (barometric, above the boot-time level). The table's
samples are those of the velocity source (GPS / GLOBAL_POSITION_INT), else of the attitude; the
rest is interpolated to them. A log that ends inside a message keeps what was read before.
"""

from __future__ import annotations

import math
import os

import numpy as np

from uavtune.errors import UserError
from uavtune.io.telemetry import TelemetryTable

EXTRA = "ardupilot"


def _series(rows: list[tuple]) -> tuple[np.ndarray, np.ndarray] | None:
    if len(rows) < 2:
        return None
    a = np.asarray(rows, np.float64)
    a = a[np.argsort(a[:, 0], kind="stable")]
    keep = np.concatenate(([True], np.diff(a[:, 0]) > 0))
    return a[keep, 0], a[keep, 1:]


def _read(where: str, kind: str) -> dict[str, list[tuple]]:
    try:
        from pymavlink import DFReader, mavutil
    except ImportError:
        raise UserError(
            f"{where}: reading ArduPilot logs needs the '{EXTRA}' extra (pip install 'uavtune[{EXTRA}]')"
        ) from None
    got: dict[str, list[tuple]] = {k: [] for k in ("gps", "att", "rng", "alt", "baro")}
    try:
        if kind == "tlog":
            log = mavutil.mavlogfile(where, robust_parsing=True)
            types = ["GLOBAL_POSITION_INT", "ATTITUDE", "DISTANCE_SENSOR"]
        else:
            log = DFReader.DFReader_binary(where) if kind == "dataflash" else DFReader.DFReader_text(where)
            types = ["GPS", "ATT", "RFND", "CTUN", "BARO"]
        while True:
            m = log.recv_match(type=types)
            if m is None:
                break
            t = m.get_type()
            if t == "GPS" and getattr(m, "Status", 3) >= 3:
                c = math.radians(m.GCrs)
                lat, lon = m.Lat, m.Lng
                if abs(lat) > 180:  # an old log without the multiplier
                    lat, lon = lat * 1e-7, lon * 1e-7
                got["gps"].append((m.TimeUS / 1e6, lat, lon, m.Spd * math.cos(c), m.Spd * math.sin(c)))
            elif t == "ATT":
                got["att"].append((m.TimeUS / 1e6, m.Roll, m.Pitch, m.Yaw))
            elif t == "RFND":
                got["rng"].append((m.TimeUS / 1e6, m.Dist))
            elif t == "CTUN":
                got["alt"].append((m.TimeUS / 1e6, m.Alt))
            elif t == "BARO":
                got["baro"].append((m.TimeUS / 1e6, m.Alt))
            elif t == "GLOBAL_POSITION_INT":
                tb = m.time_boot_ms / 1000.0
                got["gps"].append((tb, m.lat * 1e-7, m.lon * 1e-7, m.vx / 100.0, m.vy / 100.0))
                got["alt"].append((tb, m.relative_alt / 1000.0))
            elif t == "ATTITUDE":
                got["att"].append((m.time_boot_ms / 1000.0, *(math.degrees(v) for v in (m.roll, m.pitch, m.yaw))))
            elif t == "DISTANCE_SENSOR" and getattr(m, "orientation", 25) == 25:  # facing down
                got["rng"].append((m.time_boot_ms / 1000.0, m.current_distance / 100.0))
    except FileNotFoundError:
        raise UserError(f"{where}: no such telemetry file") from None
    except Exception as e:  # pymavlink raises plain exceptions on damaged files
        if not any(got.values()):
            raise UserError(f"{where}: not a readable ArduPilot log ({type(e).__name__}: {e})") from None
        got["damaged"] = [(str(e),)]
    return got


def from_ardupilot(path: str | os.PathLike, kind: str) -> TelemetryTable:
    """``kind``: "dataflash" (.bin), "dataflash-text" (.log) or "tlog"."""
    where = os.fspath(path)
    if kind == "dataflash-text":
        from uavtune.io.limits import check_log_file

        check_log_file(where, where)
    got = _read(where, kind)
    names = {"dataflash": "GPS / ATT", "dataflash-text": "GPS / ATT", "tlog": "GLOBAL_POSITION_INT / ATTITUDE"}
    gps, att = _series(got["gps"]), _series(got["att"])
    base = gps if gps is not None else att
    if base is None:
        raise UserError(f"{where}: no {names[kind]} messages (at least two) in the log")
    t = base[0]
    cols: dict[str, np.ndarray] = {}
    notes: list[str] = []
    if gps is not None:
        tg, g = gps
        cols["lat_deg"], cols["lon_deg"] = np.interp(t, tg, g[:, 0]), np.interp(t, tg, g[:, 1])
        cols["vn_mps"], cols["ve_mps"] = np.interp(t, tg, g[:, 2]), np.interp(t, tg, g[:, 3])
    if att is not None:
        ta, a = att
        cols["roll_deg"], cols["pitch_deg"] = np.interp(t, ta, a[:, 0]), np.interp(t, ta, a[:, 1])
        yu = np.degrees(np.unwrap(np.radians(a[:, 2])))
        cols["yaw_deg"] = (np.interp(t, ta, yu) + 180.0) % 360.0 - 180.0
    height_ref = "none: the log has no range finder, CTUN / relative_alt or BARO"
    for key, what in (
        ("rng", "above the ground: the range finder (RFND / DISTANCE_SENSOR)"),
        ("alt", "above home: CTUN.Alt / GLOBAL_POSITION_INT.relative_alt"),
        ("baro", "above the boot-time level: BARO.Alt"),
    ):
        s = _series(got[key])
        if s is not None:
            cols["altitude_m"] = np.interp(t, s[0], s[1][:, 0])
            height_ref = what
            break
    if "damaged" in got:
        notes.append(f"the log is damaged or cut short ({got['damaged'][0][0]}): read up to log time {t[-1]:.2f} s")
    tab = TelemetryTable(where, t, cols)
    tab.kind, tab.height_ref, tab.notes = "ardupilot", height_ref, notes
    return tab
