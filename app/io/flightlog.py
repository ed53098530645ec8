"""Flight logs behind the one telemetry interface: recognised by content, read into a
:class:`~uavtune.io.telemetry.TelemetryTable` (time -> height, attitude, position, velocity).

Formats (docs/telemetry.md): the telemetry CSV, DJI ``.SRT`` subtitles (:mod:`uavtune.io.srt`),
PX4 ULog (:mod:`uavtune.io.ulog`), ArduPilot DataFlash / MAVLink logs (:mod:`uavtune.io.ardupilot`).
:func:`load_any` looks at the first bytes, not the name.

Conventions of every reader: time in seconds on the log's clock; ``altitude_m`` the height above
the ground, or above the take-off point / home where the log has nothing better (the table's
``height_ref`` says which); attitude in degrees, aerospace convention (roll right side down,
pitch nose up, yaw nose right from north); position as WGS84 latitude / longitude plus local
``north_m`` / ``east_m`` from the first fix; velocity ``vn_mps`` / ``ve_mps`` over the ground,
north / east.

Velocity from a GPS track (a DJI subtitle file has positions only): the positions are quantised
(the last printed decimal of a latitude is 0.11 m at 6 decimals, 11 m at 4) and repeated between
GPS updates, so differencing neighbouring entries gives noise of several m/s. Each coordinate is
fitted with a straight line over a centred time window (a local linear regression, the
first-order Savitzky-Golay filter for uneven spacing); the slope is the velocity, the line's value
the smoothed position. Uniform quantisation noise of step q gives a slope error of about
q / (W^1.5 sqrt(rate)) for a window of W seconds, so W is the shortest that keeps it under
0.05 m/s, at least 1 s and 3 entries, at most 10 s (where the noise of coarse old formats stays
visible, e.g. 0.35 m/s at 4 decimals and 1 Hz). Between entries the track is a cubic Hermite
curve through the smoothed positions with those slopes, and the velocity its exact derivative.
"""

from __future__ import annotations

import math
import os

import numpy as np

from uavtune.errors import UserError, check_input_file
from uavtune.io.telemetry import TelemetryTable, in_time_order

WGS84_A = 6378137.0
WGS84_E2 = 6.69437999014e-3
SPEED_NOISE_MPS = 0.05  # the track speed's target noise from quantisation
WINDOW_MIN_S, WINDOW_MAX_S = 1.0, 10.0
MAX_SPEED_MPS = 60.0  # a step between fixes faster than this is a break in the track

ULOG_MAGIC = b"ULog\x01\x12\x35"
#: what a file named like a binary flight log must start with (else the error says so)
BINARY_LOGS = {
    ".ulg": ("a PX4 ULog", "the bytes 'ULog'"),
    ".bin": ("an ArduPilot DataFlash log", "the bytes A3 95"),
    ".tlog": ("a MAVLink telemetry log", "an 8-byte time stamp, then a MAVLink packet"),
}


def metres_per_degree(lat_deg: float) -> tuple[float, float]:
    """(north, east) metres per degree of latitude / longitude at ``lat_deg`` on the WGS84 ellipsoid."""
    s = math.sin(math.radians(lat_deg))
    w = 1.0 - WGS84_E2 * s * s
    m = WGS84_A * (1.0 - WGS84_E2) / w**1.5  # meridional radius
    n = WGS84_A / math.sqrt(w)  # prime-vertical radius
    return math.radians(1.0) * m, math.radians(1.0) * n * math.cos(math.radians(lat_deg))


def track_window_s(step_m: float, rate_hz: float) -> float:
    """The smoothing window for positions quantised to ``step_m`` at ``rate_hz`` (module docstring)."""
    w = (step_m / (SPEED_NOISE_MPS * math.sqrt(max(rate_hz, 1e-6)))) ** (2.0 / 3.0) if step_m > 0 else 0.0
    return float(min(WINDOW_MAX_S, max(w, WINDOW_MIN_S, 3.0 / max(rate_hz, 1e-6))))


def local_linear(t: np.ndarray, x: np.ndarray, window_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(fitted value, slope) of a least-squares line through the samples within +-window/2 of each t."""
    tc = t - t[0]
    lo = np.searchsorted(tc, tc - window_s / 2.0, side="left")
    hi = np.searchsorted(tc, tc + window_s / 2.0, side="right")

    def csum(v):
        return np.concatenate(([0.0], np.cumsum(v)))

    S1, St, Stt, Sx, Stx = csum(np.ones_like(tc)), csum(tc), csum(tc * tc), csum(x), csum(tc * x)
    n = S1[hi] - S1[lo]
    st, stt, sx, stx = St[hi] - St[lo], Stt[hi] - Stt[lo], Sx[hi] - Sx[lo], Stx[hi] - Stx[lo]
    den = n * stt - st * st
    with np.errstate(invalid="ignore", divide="ignore"):
        slope = np.where(den > 1e-12, (n * stx - st * sx) / np.where(den > 1e-12, den, 1.0), 0.0)
    mean_t, mean_x = st / n, sx / n
    return mean_x + slope * (tc - mean_t), slope


class Track:
    """A smoothed GPS track: positions (north, east metres) and their exact derivative. A step
    between two fixes faster than ``MAX_SPEED_MPS`` (a cut in the recording, a GPS reset) splits
    the track; between the pieces position and velocity are NaN."""

    def __init__(self, t: np.ndarray, north: np.ndarray, east: np.ndarray, step_m: float):
        from scipy.interpolate import CubicHermiteSpline

        self.t = t
        self.windows: list[float] = []
        dt = np.diff(t)
        jump = np.hypot(np.diff(north), np.diff(east)) > MAX_SPEED_MPS * np.maximum(dt, 1e-3) + 3.0 * step_m + 1.0
        cuts = np.concatenate(([0], np.flatnonzero(jump) + 1, [len(t)]))
        self.n_breaks = int(jump.sum())
        self.north, self.east = np.empty_like(north), np.empty_like(east)
        self.vn, self.ve = np.empty_like(north), np.empty_like(east)
        self._pieces = []
        for a, b in zip(cuts[:-1], cuts[1:], strict=True):
            ts = t[a:b]
            rate = (len(ts) - 1) / (ts[-1] - ts[0]) if b - a >= 2 and ts[-1] > ts[0] else 1.0
            window_s = track_window_s(step_m, rate)
            self.windows.append(window_s)
            n_s, vn = local_linear(ts, north[a:b], window_s)
            e_s, ve = local_linear(ts, east[a:b], window_s)
            self.north[a:b], self.east[a:b], self.vn[a:b], self.ve[a:b] = n_s, e_s, vn, ve
            if b - a >= 2:
                pn = CubicHermiteSpline(ts, n_s, vn, extrapolate=False)
                pe = CubicHermiteSpline(ts, e_s, ve, extrapolate=False)
                self._pieces.append((ts[0], ts[-1], pn, pe, pn.derivative(), pe.derivative()))

    def _eval(self, t, which: int) -> tuple[np.ndarray, np.ndarray]:
        t = np.atleast_1d(np.asarray(t, np.float64))
        a, b = np.full(t.shape, np.nan), np.full(t.shape, np.nan)
        for t0, t1, *f in self._pieces:
            m = (t >= t0) & (t <= t1)
            if m.any():
                a[m], b[m] = f[which](t[m]), f[which + 1](t[m])
        return a, b

    def position(self, t) -> tuple[np.ndarray, np.ndarray]:
        return self._eval(t, 0)

    def velocity(self, t) -> tuple[np.ndarray, np.ndarray]:
        return self._eval(t, 2)


def gps_outliers(north: np.ndarray, east: np.ndarray, rate_hz: float, step_m: float) -> np.ndarray:
    """True for the positions to keep: a position farther than max(10 m, 5 steps) from the running
    median of about 1 s around it is a GPS jump (the fix returns to the track after it)."""
    from scipy.ndimage import median_filter

    k = int(max(3, round(rate_hz))) | 1
    if len(north) < k:
        return np.ones(len(north), bool)
    tol = max(10.0, 5.0 * step_m)
    dn = np.abs(north - median_filter(north, size=k, mode="nearest"))
    de = np.abs(east - median_filter(east, size=k, mode="nearest"))
    return (dn <= tol) & (de <= tol)


HEIGHT_SPIKE_M = 100.0  # a height this far from the median of the entries around it is damage


def height_spikes(h: np.ndarray) -> np.ndarray:
    """True for the finite heights farther than ``HEIGHT_SPIKE_M`` from the median of the 9 finite
    heights around them (a small UAV does not climb 100 m between neighbouring entries and back;
    a digit damaged in the text does)."""
    from scipy.ndimage import median_filter

    out = np.zeros(len(h), bool)
    ok = np.flatnonzero(np.isfinite(h))
    if len(ok) >= 3:
        v = h[ok]
        out[ok] = np.abs(v - median_filter(v, size=min(9, len(v) | 1), mode="nearest")) > HEIGHT_SPIKE_M
    return out


def _fill(t: np.ndarray, v: np.ndarray) -> np.ndarray:
    ok = np.isfinite(v)
    return v if ok.all() else np.interp(t, t[ok], v[ok])


def from_srt(path: str | os.PathLike, text: str | None = None) -> TelemetryTable:
    """A DJI subtitle file as a telemetry table (time = the timecodes, on the video's clock)."""
    from uavtune.io.srt import HEIGHTS, parse_srt

    where = os.fspath(path)
    d = parse_srt(where, text)
    n = d.n_entries
    tc, dates = d.field("timecode_s"), d.field("date_s")
    if np.isfinite(tc).any():
        t, clock = tc, "timecode"
    elif np.isfinite(dates).any():
        t, clock = dates - np.nanmin(dates), "date"
    else:
        raise UserError(f"{where}: none of the {n} subtitle entries has a timecode or a date")
    # times must increase: the longest run of entries in time order is kept, so one damaged
    # timecode (or a repeated / backward one) costs that entry, not every entry after it
    keep = np.zeros(n, bool)
    keep[in_time_order(t)] = True
    notes = []
    n_bad_time = n - int(keep.sum())
    if n_bad_time:
        first = int(np.flatnonzero(~keep)[0]) + 1
        notes.append(
            f"{n_bad_time} of {n} entries without a {clock} in time order with the rest skipped "
            f"(the first: entry {first})"
        )
    t = t[keep]
    cols: dict[str, np.ndarray] = {}
    lat, lon = d.field("lat_deg")[keep], d.field("lon_deg")[keep]
    fix = np.isfinite(lat) & np.isfinite(lon) & ~((lat == 0) & (lon == 0)) & (np.abs(lat) <= 90) & (np.abs(lon) <= 180)
    height_ref = "none: the file has no height above the ground or the take-off point"
    for name, what in HEIGHTS:
        h = d.fields.get(name)
        if h is not None and np.isfinite(h[keep]).any():
            hk = h[keep].copy()
            spikes = height_spikes(hk)
            if spikes.any():
                first = int(np.flatnonzero(keep)[np.flatnonzero(spikes)[0]]) + 1
                notes.append(
                    f"{int(spikes.sum())} {name} height(s) more than {HEIGHT_SPIKE_M:g} m off their neighbours "
                    f"taken as damaged and interpolated (the first: entry {first})"
                )
                hk[spikes] = np.nan
            cols["altitude_m"] = _fill(t, hk)
            height_ref = what
            miss = int((~np.isfinite(h[keep])).sum())
            if miss:
                notes.append(f"{name} missing in {miss} of {len(t)} entries (interpolated)")
            break
    if "altitude_m" not in cols and ("altitude" in d.fields or "abs_alt" in d.fields):
        height_ref = "none: the file has only an altitude above sea level, not the height above the ground"
    # the camera hangs in a gimbal that holds it level: the aircraft's roll and pitch are not the
    # camera's, so only a yaw is given (the gimbal's heading, else the aircraft's)
    for src in ("gimbal_yaw_deg", "yaw_deg"):
        v = d.fields.get(src)
        if v is not None and np.isfinite(v[keep]).all():
            cols["yaw_deg"] = v[keep]
            break
    tab_t = t
    track = None
    if fix.sum() >= 2:
        tf = t[fix]
        lat0, lon0 = float(lat[fix][0]), float(lon[fix][0])
        mn, me = metres_per_degree(lat0)
        north, east = (lat[fix] - lat0) * mn, (lon[fix] - lon0) * me
        rate = (len(tf) - 1) / (tf[-1] - tf[0]) if tf[-1] > tf[0] else 1.0
        step = 10.0 ** (-d.lat_decimals) * mn if d.lat_decimals else mn
        good = gps_outliers(north, east, rate, step)
        if (~good).any():
            first = int(np.flatnonzero(keep)[np.flatnonzero(fix)[np.flatnonzero(~good)[0]]]) + 1
            notes.append(f"{int((~good).sum())} GPS position jump(s) dropped (the first: entry {first})")
            tf, north, east = tf[good], north[good], east[good]
        track = Track(tf, north, east, step)
        cols["lat_deg"], cols["lon_deg"] = _fill(t, np.where(fix, lat, np.nan)), _fill(t, np.where(fix, lon, np.nan))
        pn, pe = track.position(t)
        vn, ve = track.velocity(t)
        cols.update(north_m=_fill(t, pn), east_m=_fill(t, pe), vn_mps=_fill(t, vn), ve_mps=_fill(t, ve))
        if track.n_breaks:
            notes.append(
                f"the GPS track jumps {track.n_breaks} time(s) (faster than {MAX_SPEED_MPS:g} m/s): no speed across"
            )
        if (~fix).sum():
            notes.append(f"{int((~fix).sum())} of {len(t)} entries without a GPS position")
        notes.append(
            f"speed from the GPS track: local linear fit over {max(track.windows):.1f} s "
            f"({d.lat_decimals} decimals = {step:.2f} m steps at {rate:.1f} Hz)"
        )
    if len(tab_t) == 0:
        raise UserError(f"{where}: none of the {n} subtitle entries has a usable time")
    tab = TelemetryTable(where, tab_t, cols)
    tab.kind, tab.height_ref, tab.notes = "srt", height_ref, notes
    tab.hold_s = tab.interval_s  # an entry is shown (holds) for its interval; the 1 Hz layouts start at 1 s
    tab.track = track
    if track is not None:
        tab.velocity = track.velocity
    tab.gps_order = d.gps_order
    return tab


def sniff(path: str | os.PathLike) -> str:
    """``"ulog"``, ``"srt"``, ``"csv"``, ``"dataflash"`` (binary), ``"dataflash-text"`` or ``"tlog"``
    from the file's first bytes; a UserError for a file named as a binary log (``BINARY_LOGS``) that
    is none of them."""
    where = os.fspath(path)
    check_input_file(where)
    try:
        with open(where, "rb") as f:
            head = f.read(4096)
    except FileNotFoundError:
        raise UserError(f"{where}: no such telemetry file") from None
    except OSError as e:
        raise UserError(f"{where}: cannot be read ({e.strerror or e})") from None
    if head.startswith(ULOG_MAGIC[:4]):
        return "ulog"
    if head[:2] == b"\xa3\x95":
        return "dataflash"
    if len(head) > 9 and head[8] in (0xFE, 0xFD):  # a .tlog: 8-byte timestamp (us, big endian), then MAVLink
        us = int.from_bytes(head[:8], "big")
        if 946684800e6 <= us <= 4102444800e6:  # 2000..2100
            return "tlog"
    from uavtune.io.srt import decode_text, looks_like_srt

    text = decode_text(head)
    if looks_like_srt(text):
        return "srt"
    if text.startswith("FMT,") or "\nFMT, " in text[:2000]:
        return "dataflash-text"
    if where.lower().endswith(".srt") and (not text.strip() or text.strip().lstrip("\ufeff").isdigit()):
        return "srt"  # an empty subtitle file, or one cut after its first entry number
    ext = os.path.splitext(where)[1].lower()
    if ext in BINARY_LOGS:  # named as a binary log, but its content is none: say so, not "not a CSV"
        kind, first = BINARY_LOGS[ext]
        raise UserError(f"{where}: not {kind}: it starts with {head[:8]!r}, expected {first}")
    return "csv"


def load_any(path: str | os.PathLike) -> TelemetryTable:
    """Any telemetry file, recognised by content (one-line UserError naming the file when bad)."""
    from uavtune.io.telemetry import load_telemetry

    where = os.fspath(path)
    kind = sniff(where)
    if kind == "ulog":
        from uavtune.io.ulog import from_ulog

        return from_ulog(where)
    if kind == "srt":
        return from_srt(where)
    if kind in ("dataflash", "dataflash-text", "tlog"):
        from uavtune.io.ardupilot import from_ardupilot

        return from_ardupilot(where, kind)
    return load_telemetry(where)


def srt_beside(video: str | os.PathLike) -> str | None:
    """The subtitle file with the video's base name beside it (``DJI_0001.MP4`` -> ``DJI_0001.SRT``).

    Only a regular file that is not a symbolic link counts: the file is found, not named by the
    user, so it must be what it looks like, in the video's own folder (a link could point
    anywhere, and the workbench reads files only where the user pointed it)."""
    base, _ = os.path.splitext(os.fspath(video))
    for ext in (".SRT", ".srt", ".Srt"):
        if os.path.isfile(base + ext) and not os.path.islink(base + ext):
            return base + ext
    return None
