"""Telemetry CSV: ``t_s,altitude_m[,roll_deg,pitch_deg,yaw_deg]``.

The header names the columns (any order, surrounding spaces ignored). ``t_s`` (seconds on the
video's clock) and ``altitude_m`` (height above the ground, metres) are required; the angles are
optional. Other columns (a log's extra fields: battery, GPS, ...) are ignored, and the table's
:attr:`~TelemetryTable.notes` name them, so a misspelt angle column is seen rather than silently
dropped. Times must strictly increase. Blank lines and lines starting with ``#`` are skipped.
Every row has one cell per header column (a row with more or fewer cells is an error naming the
line), and every cell of a used column must be a finite number within its range: a bad cell is an
error naming the file, the line and the column, never a silently dropped row. The ranges:

- ``altitude_m``: 0 < h < 100000 m, the range ``--altitude`` takes;
- ``roll_deg`` and ``pitch_deg``: -90 <= angle <= 90 deg. A multirotor can roll past 90 deg in a
  flip, but the camera then looks above the horizon and no pipeline's ground projection (nor the
  levelling of the corners pipeline) means anything there; such a row is refused rather than
  kept, so the user sees where it is (cut those rows, or the flip, from the CSV);
- ``yaw_deg``: any angle within +-1000000 deg. Yaw is an angle, so values past 360 are fine (a
  log's unwrapped yaw of a long orbit); beyond a million degrees (2777 turns) the number is
  garbage, not a heading, and float rounding leaves no heading in it anyway.

:meth:`TelemetryTable.at` interpolates linearly between samples and holds the end values outside
the covered range (use :meth:`TelemetryTable.check_covers` to refuse a video that runs beyond
it). Yaw is interpolated on the circle (350 deg -> 10 deg passes through 0, not 180) and returned
in [0, 360) when every sample is non-negative, else in (-180, 180].
"""

from __future__ import annotations

import contextlib
import csv
import io
import math
import os
import sys
from collections.abc import Iterable

import numpy as np

from uavtune.errors import UserError, check_input_file
from uavtune.io.limits import check_log_file
from uavtune.pipelines.base import Telemetry

REQUIRED = ("t_s", "altitude_m")
OPTIONAL = ("roll_deg", "pitch_deg", "yaw_deg")
#: the largest height above the ground taken (metres): by ``--altitude``, the GUI and a telemetry CSV
MAX_ALTITUDE_M = 1e5
#: column -> (low, high, inclusive, what is expected): the range of each used value (module docstring)
RANGES = {
    "altitude_m": (0.0, MAX_ALTITUDE_M, False, f"a height above the ground in (0, {MAX_ALTITUDE_M:.0f}) m"),
    "roll_deg": (-90.0, 90.0, True, "a roll within -90..90 deg (beyond it the camera does not face the ground)"),
    "pitch_deg": (-90.0, 90.0, True, "a pitch within -90..90 deg (beyond it the camera does not face the ground)"),
    "yaw_deg": (-1e6, 1e6, True, "a yaw angle within +-1000000 deg"),
    # a clock in seconds, from the video's start or a log's: 1e9 s is 31 years
    "t_s": (-1e9, 1e9, True, "a time within +-1e9 s"),
}


#: a flight log's height under this is not used (the vehicle is on the ground or below its take-off point)
MIN_LOG_HEIGHT_M = 0.5
#: columns a flight log may add (interpolated like the others; see uavtune.io.flightlog)
LOG_COLUMNS = ("lat_deg", "lon_deg", "north_m", "east_m", "vn_mps", "ve_mps")


class _Discard(io.TextIOBase):
    def write(self, s: str) -> int:
        return len(s)


@contextlib.contextmanager
def quiet_prints(c_level: bool = False):
    """A context in which what a log library prints on stdout / stderr (pyulog's and pymavlink's
    complaints about a damaged file, up to a line per bad byte) is discarded: the reader's notes
    say what was skipped. ``c_level``: also what compiled code writes to the process's stderr
    (file descriptor 2; pymavlink's fast DataFlash indexer), for the duration of the context."""
    with contextlib.ExitStack() as stack:
        stack.enter_context(contextlib.redirect_stdout(_Discard()))
        stack.enter_context(contextlib.redirect_stderr(_Discard()))
        if c_level:
            try:
                sys.__stderr__.flush()
                saved = os.dup(2)
                null = os.open(os.devnull, os.O_WRONLY)
            except (AttributeError, OSError, ValueError):
                saved = None
            if saved is not None:
                os.dup2(null, 2)
                os.close(null)

                def restore():
                    os.dup2(saved, 2)
                    os.close(saved)

                stack.callback(restore)
        yield


def in_time_order(t) -> np.ndarray:
    """Indices of the longest run of samples whose times strictly increase, in their order in the
    file (NaN times left out). A flight log is written in time order, so a sample out of that
    order is damage: a time that jumps ahead (a flipped bit, a corrupt record) or back (a block
    written twice) costs the samples it disagrees with, not everything after it, as keeping only
    the times after the running maximum would."""
    import bisect

    t = np.asarray(t, dtype=np.float64)
    idx = np.flatnonzero(np.isfinite(t))
    v = t[idx]
    if len(v) < 2 or bool(np.all(np.diff(v) > 0)):
        return idx
    tails: list[float] = []  # the smallest last time of an increasing run of each length
    tail_at: list[int] = []  # ... and its position in v
    prev = np.full(len(v), -1, dtype=np.int64)
    for i, x in enumerate(v.tolist()):
        k = bisect.bisect_left(tails, x)
        if k < len(tails) and tails[k] == x:
            continue  # a repeated time: the first sample with it is kept
        if k:
            prev[i] = tail_at[k - 1]
        if k == len(tails):
            tails.append(x)
            tail_at.append(i)
        else:
            tails[k], tail_at[k] = x, i
    out = np.empty(len(tails), dtype=np.int64)
    i = tail_at[-1]
    for k in range(len(tails) - 1, -1, -1):
        out[k], i = i, prev[i]
    return idx[out]


class TelemetryTable:
    """Samples on the log's clock. ``offset_s`` is the log time of the video's first frame:
    :meth:`at` takes a video time and reads the log at ``t + offset_s``. A flight log sets
    ``kind`` (``"csv"``, ``"srt"``, ``"ulog"``), ``height_ref`` (what ``altitude_m`` is measured
    from), ``notes`` (what was skipped or assumed) and may carry a ``velocity`` function
    ``t_log -> (vn, ve)`` (arrays) that is exact where the columns are samples of it."""

    def __init__(self, path: str, t: np.ndarray, columns: dict[str, np.ndarray]):
        self.path = path
        self.t = np.asarray(t, dtype=np.float64)
        self.columns = {k: np.asarray(v, dtype=np.float64) for k, v in columns.items()}
        self.offset_s = 0.0
        self.kind = "csv"
        self.height_ref = "above the ground (as the CSV says)"
        self.notes: list[str] = []
        self.velocity = None
        #: how long the first and the last sample hold (a subtitle entry is shown for its interval)
        self.hold_s = 0.0
        #: a GPS track's smoothed positions and velocity (uavtune.io.flightlog.Track), when read from one
        self.track = None
        yaw = self.columns.get("yaw_deg")
        if yaw is not None:
            self._yaw_unwrapped = np.degrees(np.unwrap(np.radians(yaw)))
            self._yaw_signed = bool(np.any(yaw < 0))

    def __len__(self) -> int:
        return len(self.t)

    @property
    def t0(self) -> float:
        return float(self.t[0])

    @property
    def t1(self) -> float:
        return float(self.t[-1])

    @property
    def interval_s(self) -> float:
        """The typical (median) sample interval; 0 for a single sample."""
        return float(np.median(np.diff(self.t))) if len(self.t) > 1 else 0.0

    def _interp(self, name: str, t: float) -> float | None:
        col = self.columns.get(name)
        if col is None:
            return None
        return float(np.interp(t, self.t, col))

    @property
    def has_velocity(self) -> bool:
        return "vn_mps" in self.columns and "ve_mps" in self.columns

    def velocity_at(self, t_log) -> tuple[np.ndarray, np.ndarray]:
        """(vn, ve) in m/s at log times ``t_log`` (array); NaN outside the samples."""
        t_log = np.asarray(t_log, dtype=np.float64)
        if self.velocity is not None:
            vn, ve = self.velocity(t_log)
        else:
            vn = np.interp(t_log, self.t, self.columns["vn_mps"])
            ve = np.interp(t_log, self.t, self.columns["ve_mps"])
        out = (t_log < self.t[0] - 1e-9) | (t_log > self.t[-1] + 1e-9)
        return np.where(out, np.nan, vn), np.where(out, np.nan, ve)

    def at(self, t: float) -> Telemetry:
        """Telemetry at video time ``t`` (seconds; the log is read at ``t + offset_s``), linearly
        interpolated."""
        t = t + self.offset_s
        yaw = None
        if "yaw_deg" in self.columns:
            y = float(np.interp(t, self.t, self._yaw_unwrapped)) % 360.0
            if self._yaw_signed and y > 180.0:
                y -= 360.0
            yaw = y
        vel = (None, None)
        if self.has_velocity:
            vn, ve = self.velocity_at([t])
            vel = (float(vn[0]), float(ve[0]))
        alt = self._interp("altitude_m", t)
        if alt is not None and self.kind != "csv" and alt < MIN_LOG_HEIGHT_M:
            alt = None  # on the ground, or below the take-off point: no metric speed from it
        return Telemetry(
            altitude_m=alt,
            roll_deg=self._interp("roll_deg", t),
            pitch_deg=self._interp("pitch_deg", t),
            yaw_deg=yaw,
            lat_deg=self._interp("lat_deg", t),
            lon_deg=self._interp("lon_deg", t),
            vn_mps=vel[0],
            ve_mps=vel[1],
        )

    def check_covers(self, t0: float, t1: float, path: str | os.PathLike | None = None) -> None:
        """UserError unless the samples cover video times [t0, t1] (at ``offset_s``) within half a
        sample interval."""
        where = self.path if path is None else os.fspath(path)
        tol = max(0.5 * self.interval_s, self.hold_s) + 1e-9
        o = self.offset_s
        cover = f"telemetry covers t = {self.t0:.2f}..{self.t1:.2f} s"
        at = f" (log time {t1 + o:.2f} s at offset {o:g} s)" if o else ""
        hint = "; set the telemetry offset (the log time of the video's first frame{})"
        if t1 + o > self.t1 + tol:
            raise UserError(f"{where}: {cover} but the video runs to {t1:.2f} s{at}{hint.format('')}")
        if t0 + o < self.t0 - tol:
            at = f" (log time {t0 + o:.2f} s at offset {o:g} s)" if o else ""
            first = f", e.g. {self.t0 - t0:.2f} to start the video at the log's first sample"
            raise UserError(f"{where}: {cover} but the video starts at {t0:.2f} s{at}{hint.format(first)}")


def _rows(f: Iterable[str]):
    reader = csv.reader(f)
    for row in reader:
        if not row or all(not c.strip() for c in row):
            continue
        if row[0].lstrip().startswith("#"):
            continue
        yield reader.line_num, row


def load_telemetry(path: str | os.PathLike) -> TelemetryTable:
    where = os.fspath(path)
    check_input_file(where)
    check_log_file(where, where)
    try:
        f = open(where, newline="", encoding="utf-8-sig")
    except FileNotFoundError:
        raise UserError(f"{where}: no such telemetry file") from None
    except OSError as e:
        raise UserError(f"{where}: cannot be read ({e.strerror or e})") from None
    with f:
        try:
            rows = _rows(f)
            first = next(rows, None)
            if first is None:
                raise UserError(f"{where}: empty file: expected a header t_s,altitude_m[,roll_deg,pitch_deg,yaw_deg]")
            _, header = first
            names = [h.strip() for h in header]
            missing = [r for r in REQUIRED if r not in names]
            if missing and len(names) == 1:
                sep = next((c for c in (";", "\t", "|") if c in names[0]), None)
                if sep is not None:
                    shown = {"\t": "tabs"}.get(sep, repr(sep))
                    raise UserError(
                        f"{where}: the header's columns are separated by {shown}: expected commas "
                        "(t_s,altitude_m[,roll_deg,pitch_deg,yaw_deg])"
                    )
            if missing:
                raise UserError(
                    f"{where}: missing column {missing[0]!r} in the header "
                    f"(expected t_s,altitude_m[,roll_deg,pitch_deg,yaw_deg], got {','.join(names)})"
                )
            used = [c for c in REQUIRED + OPTIONAL if c in names]
            dup = [c for c in used if names.count(c) > 1]
            if dup:
                raise UserError(f"{where}: column {dup[0]!r} appears twice in the header")
            idx = {c: names.index(c) for c in used}
            other = [n for n in names if n and n not in used]
            data: dict[str, list[float]] = {c: [] for c in used}
            prev_t = None
            for line, row in rows:
                if len(row) != len(names):
                    short = [c for c in used if idx[c] >= len(row)]
                    if short:
                        raise UserError(
                            f"{where}: line {line}: column {short[0]!r} is missing "
                            f"(the row has {len(row)} cells, the header {len(names)})"
                        )
                    raise UserError(
                        f"{where}: line {line}: the row has {len(row)} cells but the header {len(names)} "
                        "(expected one cell per column)"
                    )
                values = {}
                for c in used:
                    cell = row[idx[c]].strip()
                    try:
                        v = float(cell)
                    except ValueError:
                        v = float("nan")
                    if not math.isfinite(v):
                        raise UserError(f"{where}: line {line}, column {c}: {cell!r} is not a number")
                    if c in RANGES:
                        lo, hi, inclusive, expected = RANGES[c]
                        if not (lo <= v <= hi if inclusive else lo < v < hi):
                            raise UserError(
                                f"{where}: line {line}, column {c}: {cell!r} is out of range: expected {expected}"
                            )
                    values[c] = v
                t = values["t_s"]
                if prev_t is not None and t <= prev_t:
                    raise UserError(
                        f"{where}: line {line}, column t_s: t = {t:g} is not after the previous "
                        f"row's t = {prev_t:g} (times must increase)"
                    )
                prev_t = t
                for c in used:
                    data[c].append(values[c])
        except UnicodeDecodeError:
            raise UserError(f"{where}: not a text file (expected a telemetry CSV)") from None
        except csv.Error as e:
            raise UserError(f"{where}: not a valid CSV file ({e})") from None
    if not data["t_s"]:
        raise UserError(f"{where}: no data rows after the header")
    t = np.array(data.pop("t_s"))
    table = TelemetryTable(where, t, {c: np.array(v) for c, v in data.items()})
    if other:
        known = ", ".join(REQUIRED + OPTIONAL)
        table.notes.append(f"column(s) {', '.join(repr(n) for n in other)} ignored (the columns read: {known})")
    return table
