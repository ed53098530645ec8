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
A range finder counts only facing down (RFND.Orient / DISTANCE_SENSOR.orientation 25). A message
out of time order or with impossible values (``VALID``) is dropped and counted.
"""

from __future__ import annotations

import math
import os

import numpy as np

from uavtune.errors import UserError
from uavtune.io.telemetry import TelemetryTable, in_time_order, quiet_prints

EXTRA = "ardupilot"


#: what a message's values may be (time since boot, then each value): a DataFlash log carries no
#: checksum, so a damaged record reads as numbers; one outside these is dropped and counted
MAX_BOOT_S = 1e7  # 115 days since boot
VALID = {
    "gps": ((-90.0, 90.0), (-180.0, 180.0), (-300.0, 300.0), (-300.0, 300.0)),  # lat, lon, vn, ve
    "att": ((-180.0, 180.0), (-90.0, 90.0), (-360.0, 360.0)),  # roll, pitch, yaw (ATT: 0..360)
    "rng": ((0.0, 1e4),),
    "alt": ((-1e5, 1e5),),
    "baro": ((-1e5, 1e5),),
}


def _series(rows: list[tuple], key: str, dropped: dict[str, int]) -> tuple[np.ndarray, np.ndarray] | None:
    """(times, values) of the messages in file order whose values are valid (``VALID``) and whose
    times increase (the longest run in time order, uavtune.io.telemetry.in_time_order); the
    number of messages left out is added to ``dropped[key]``."""
    if not rows:
        return None
    a = np.asarray(rows, np.float64)
    ok = np.isfinite(a).all(axis=1) & (a[:, 0] >= 0.0) & (a[:, 0] <= MAX_BOOT_S)
    for j, (lo, hi) in enumerate(VALID[key], start=1):
        ok &= (a[:, j] >= lo) & (a[:, j] <= hi)
    if key == "gps":
        ok &= (a[:, 1] != 0.0) | (a[:, 2] != 0.0)  # no fix yet
    a = a[ok]
    keep = in_time_order(a[:, 0])
    dropped[key] = dropped.get(key, 0) + len(rows) - len(keep)
    if len(keep) < 2:
        return None
    return a[keep, 0], a[keep, 1:]


def _in_degrees(m) -> bool:
    """Whether a GPS message's Lat is in degrees: its format letter is ``L`` (an integer of 1e-7 deg
    that pymavlink scales, or a text log's degrees); a format without it is a plain integer. Decided
    by the format, never by the value (a damaged latitude of 200 deg is not 2e-5 deg)."""
    fmt = getattr(m, "fmt", None)
    try:
        return fmt.format[fmt.columns.index("Lat")] == "L"
    except (AttributeError, ValueError, IndexError):
        return abs(m.Lat) <= 180.0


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
            with quiet_prints(c_level=True):  # the indexer reports each bad header on stderr
                log = DFReader.DFReader_binary(where) if kind == "dataflash" else DFReader.DFReader_text(where)
            types = ["GPS", "ATT", "RFND", "CTUN", "BARO"]
        while True:
            with quiet_prints():  # pymavlink prints each bad header it skips
                m = log.recv_match(type=types)
            if m is None:
                break
            t = m.get_type()
            if t == "GPS" and getattr(m, "Status", 3) >= 3:
                c = math.radians(m.GCrs)
                lat, lon = m.Lat, m.Lng
                if not _in_degrees(m):  # an old log writing Lat / Lng as plain integers (1e-7 deg)
                    lat, lon = lat * 1e-7, lon * 1e-7
                got["gps"].append((m.TimeUS / 1e6, lat, lon, m.Spd * math.cos(c), m.Spd * math.sin(c)))
            elif t == "ATT":
                got["att"].append((m.TimeUS / 1e6, m.Roll, m.Pitch, m.Yaw))
            elif t == "RFND" and getattr(m, "Orient", 25) == 25:  # facing down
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
    dropped: dict[str, int] = {}
    gps, att = _series(got["gps"], "gps", dropped), _series(got["att"], "att", dropped)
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
        s = _series(got[key], key, dropped)
        if s is not None:
            cols["altitude_m"] = np.interp(t, s[0], s[1][:, 0])
            height_ref = what
            break
    bad = sum(dropped.values())
    if bad:
        what = ", ".join(f"{n} {k}" for k, n in dropped.items() if n)
        notes.append(f"{bad} damaged message(s) dropped (a time out of order or a value out of range: {what})")
    if "damaged" in got:
        notes.append(f"the log is damaged or cut short ({got['damaged'][0][0]}): read up to log time {t[-1]:.2f} s")
    tab = TelemetryTable(where, t, cols)
    tab.kind, tab.height_ref, tab.notes = "ardupilot", height_ref, notes
    return tab
