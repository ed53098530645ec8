"""DJI ``.SRT`` subtitle telemetry, every layout DJI drones write beside their videos.

A subtitle file is a list of entries: an entry number on a line of its own, usually a timecode
line ``HH:MM:SS,mmm --> HH:MM:SS,mmm``, then text. The text varies by model and firmware:

* per-frame entries (Mavic 2 / 3, Air 2 / 2S, Mini, ...), often inside ``<font>`` tags:
  ``FrameCnt: 1, DiffTime: 33ms``, a date, ``[latitude: 41.424724] [longitude: 2.234156]``
  (``longtitude`` on some firmware) and ``[altitude: 117.0]`` (above sea level) or
  ``[rel_alt: 1.3 abs_alt: 132.8]`` (above the take-off point / sea level);
* one entry per second (Phantom 4, Mavic Pro / Mini, Matrice): ``GPS(lon,lat,sats)``, or with
  spaces ``GPS (lon, lat, sats)``, with the **longitude first**; ``HOME(lon,lat)``; the height in
  ``BAROMETER:h``, ``Hb:h`` or ``H 85.80m`` (above the take-off point); ``H.S`` horizontal speed;
  ``F.PRY (pitch°, roll°, yaw°)`` the aircraft's attitude, ``G.PRY`` the gimbal's;
* the Matrice 300 writes ``GPS(lat,lon,altM)``: when the third value carries the unit ``M`` it
  is an altitude, and the order is latitude first.

Time of an entry: the start of its timecode, on the video's clock (so the log time of the first
frame is 0); a file without timecodes uses its dates (seconds after the first entry's date).

The parser is driven by regular expressions over the whole text, each match assigned to its
entry by position, so an hour of 30 Hz entries is read in well under a second. An entry whose
text is cut short keeps what it has; entries without a time, and entries whose time does not
come in time order with the rest (the longest run in time order is kept), are skipped and counted.
"""

from __future__ import annotations

import datetime as _dt
import os
import re

import numpy as np

from uavtune.errors import UserError
from uavtune.io.limits import check_log_file

_NUM = r"([-+]?\d+(?:\.\d*)?)"
# led by a literal newline (the text is searched with one prepended), which regex engines find fast
RE_ENTRY = re.compile(r"\n[ \t]*(\d+)[ \t]*\r?(?=\n|$)")
RE_TIMECODE = re.compile(r"\n[ \t]*(\d+):(\d\d):(\d\d)[,.](\d{1,3})[ \t]*-->")
RE_DATE = re.compile(r"(\d{4})[-.](\d{1,2})[-.](\d{1,2})[ T](\d{1,2}):(\d\d):(\d\d)(?:[.,](\d{1,3})(?:,(\d{3}))?)?")
RE_LAT = re.compile(r"\[\s*latitude\s*:\s*" + _NUM + r"\s*\]", re.I)
RE_LON = re.compile(r"\[\s*long?t?itude\s*:\s*" + _NUM + r"\s*\]", re.I)
RE_GPS = re.compile(r"GPS\s*\(\s*" + _NUM + r"\s*,\s*" + _NUM + r"\s*,\s*" + _NUM + r"\s*(M?)\s*\)", re.I)
RE_REL = re.compile(r"rel_alt\s*:\s*" + _NUM)
RE_ABS = re.compile(r"abs_alt\s*:\s*" + _NUM)
RE_ALT = re.compile(r"\[\s*altitude\s*:\s*" + _NUM + r"\s*\]")
RE_BARO = re.compile(r"BAROMETER\s*:\s*" + _NUM)
RE_HB = re.compile(r"Hb\s*:\s*" + _NUM)
RE_H = re.compile(r"(?<![\w.])H\s+" + _NUM + r"\s*m\b")
RE_HS = re.compile(r"H\.S\s+" + _NUM + r"\s*m/s")
RE_FPRY = re.compile(r"F\.PRY\s*\(\s*" + _NUM + r"\D{0,3},\s*" + _NUM + r"\D{0,3},\s*" + _NUM)
RE_GPRY = re.compile(r"G\.PRY\s*\(\s*" + _NUM + r"\D{0,3},\s*" + _NUM + r"\D{0,3},\s*" + _NUM)

#: the height fields, best first: (column, what it is)
HEIGHTS = (
    ("rel_alt", "rel_alt: height above the take-off point"),
    ("h", "H: height above the take-off point"),
    ("baro", "BAROMETER: barometric height above the take-off point"),
    ("hb", "Hb: barometric height above the take-off point"),
)


class SrtData:
    """The parsed entries: per-entry arrays (NaN where an entry lacks the field)."""

    def __init__(self, path: str, n_entries: int):
        self.path = path
        self.n_entries = n_entries
        self.fields: dict[str, np.ndarray] = {}
        self.lat_decimals = 0  # digits after the point of the latitudes (their quantisation)
        self.gps_order = ""  # "lat,lon" / "lon,lat" / "" (no GPS(...) triple)

    def field(self, name: str) -> np.ndarray:
        return self.fields.get(name, np.full(self.n_entries, np.nan))


def _assign(text: str, rx: re.Pattern, starts, n: int, groups=(1,), conv=float, key: str | None = ""):
    """Per-entry arrays of the groups of ``rx``'s matches (the last match of an entry wins).
    ``key``: a literal every match contains (the search is skipped when the text lacks it, or
    when ``key`` is None)."""
    out = [np.full(n, np.nan) for _ in groups]
    if key is None or (key and not _has(text, key)):
        return out, 0
    if conv is float and len(groups) == 1 and rx.groups == 1:
        vals = rx.findall(text)
        if len(vals) == n:  # one per entry (the per-frame layouts): in order
            out[0][:] = np.asarray(vals, dtype=np.float64)
            return out, n
    pos, vals = [], [[] for _ in groups]
    for m in rx.finditer(text):
        pos.append(m.start())
        for k, g in enumerate(groups):
            vals[k].append(conv(m.group(g)))
    if pos:
        idx = np.searchsorted(np.asarray(starts), np.asarray(pos), side="right") - 1
        ok = idx >= 0
        for k in range(len(groups)):
            out[k][idx[ok]] = np.asarray(vals[k], dtype=np.float64)[ok]
    return out, len(pos)


_PRESENT: dict[tuple[int, str], bool] = {}


def _has(text: str, key: str) -> bool:
    """``key in text``, remembered for the text being parsed (a scan of a long file costs)."""
    k = (id(text), key)
    if k not in _PRESENT:
        _PRESENT[k] = key in text
    return _PRESENT[k]


class _Starts:
    """The entries' text offsets, found only when a field is not one-per-entry (np.searchsorted-able)."""

    def __init__(self, text: str):
        self.text = text
        self.n = len(RE_ENTRY.findall(text))
        self._a = None

    def __len__(self) -> int:
        return self.n

    def __array__(self, dtype=None, copy=None):
        if self._a is None:
            self._a = np.array([m.start() for m in RE_ENTRY.finditer(self.text)], dtype=np.int64)
        return self._a


def _date_seconds(m: re.Match) -> float:
    y, mo, d, h, mi, s = (int(m.group(i)) for i in range(1, 7))
    frac = m.group(7)
    sec = _dt.datetime(y, mo, d, h, mi, s, tzinfo=_dt.UTC).timestamp()
    if frac:
        sec += int(frac) / 10 ** len(frac)
        if m.group(8):
            sec += int(m.group(8)) * 1e-6
    return sec


def read_srt_text(path: str | os.PathLike) -> str:
    where = os.fspath(path)
    check_log_file(where, where)
    try:
        raw = open(where, "rb").read()
    except FileNotFoundError:
        raise UserError(f"{where}: no such telemetry file") from None
    except OSError as e:
        raise UserError(f"{where}: cannot be read ({e.strerror or e})") from None
    return decode_text(raw)


def decode_text(raw: bytes) -> str:
    """A subtitle file's text: UTF-16 when it starts with that byte-order mark (as some Windows
    editors save it), else UTF-8 (a byte that is not, a Latin-1 letter, becomes U+FFFD), with
    the line ends of any system (CR LF, LF or CR alone) read as one newline."""
    if raw[:2] in (b"\xff\xfe", b"\xfe\xff"):
        text = raw.decode("utf-16", errors="replace")
    else:
        text = raw.decode("utf-8-sig", errors="replace")
    if "\r" in text:
        text = text.replace("\r\n", "\n").replace("\r", "\n")
    return text.lstrip("\ufeff")


def parse_srt(path: str | os.PathLike, text: str | None = None) -> SrtData:
    """Parse a DJI subtitle file; UserError (one line, naming the file) when it holds no entry."""
    where = os.fspath(path)
    text = read_srt_text(where) if text is None else text
    if "\r" in text:
        text = text.replace("\r\n", "\n").replace("\r", "\n")
    text = "\n" + text.lstrip("\ufeff")
    starts = _Starts(text)
    if len(starts) == 0:
        what = "an empty file" if not text.strip() else "no numbered subtitle entry"
        raise UserError(f"{where}: {what}: expected DJI subtitle entries (number, timecode, telemetry)")
    # an entry number is a digits-only line followed by a timecode or text; a lone number at the
    # very end (a file cut after it) is still an entry, without a time
    n = len(starts)
    d = SrtData(where, n)
    tc = RE_TIMECODE.findall(text)
    if len(tc) == n:
        a = np.asarray(tc, dtype=np.float64).reshape(-1, 4)
        d.fields["timecode_s"] = a[:, 0] * 3600 + a[:, 1] * 60 + a[:, 2] + a[:, 3] / 1000.0
    else:
        (h, mi, s, ms), _ = _assign(text, RE_TIMECODE, starts, n, groups=(1, 2, 3, 4))
        d.fields["timecode_s"] = h * 3600 + mi * 60 + s + ms / 1000.0
    dates = np.full(n, np.nan)
    dpos, dval = [], []
    # the dates are the clock only when entries lack a timecode
    for m in RE_DATE.finditer(text) if np.isnan(d.fields["timecode_s"]).any() else ():
        try:
            dval.append(_date_seconds(m))
        except ValueError:
            continue
        dpos.append(m.start())
    if dpos:
        idx = np.searchsorted(np.asarray(starts), np.asarray(dpos), side="right") - 1
        ok = idx >= 0
        dates[idx[ok]] = np.asarray(dval)[ok]
    d.fields["date_s"] = dates
    (lat,), _ = _assign(text, RE_LAT, starts, n, key="itude")
    (lon,), _ = _assign(text, RE_LON, starts, n, key="itude")
    # GPS(a, b, c): longitude first unless c is an altitude with the unit M (then latitude first)
    # every entry in the bracketed per-frame layout: the fields of the one-per-second layouts are
    # not searched for (a file mixing layouts has entries without brackets)
    per_frame = bool(np.isfinite(lat).all() and np.isfinite(lon).all())
    gps_key = None if per_frame else "GPS"
    (a, b, c, unit), n_gps = _assign(text, RE_GPS, starts, n, groups=(1, 2, 3, 4), conv=_gps_conv, key=gps_key)
    if n_gps:
        lat_first = unit == 1.0
        g_lat = np.where(lat_first, a, b)
        g_lon = np.where(lat_first, b, a)
        use = np.isnan(lat) & ~np.isnan(g_lat)
        lat = np.where(use, g_lat, lat)
        lon = np.where(use, g_lon, lon)
        d.gps_order = "lat,lon" if np.nanmax(np.where(np.isnan(unit), -1, unit)) == 1.0 else "lon,lat"
        d.fields["sats"] = np.where(lat_first, np.nan, c)
    d.fields["lat_deg"], d.fields["lon_deg"] = lat, lon
    dec = [len(m.group(1).split(".")[1]) if "." in m.group(1) else 0 for m in _first(RE_LAT, text, 50)]
    if n_gps:
        dec += [len(m.group(2).split(".")[1]) if "." in m.group(2) else 0 for m in _first(RE_GPS, text, 50)]
    d.lat_decimals = max(dec) if dec else 0
    heights = [("rel_alt", RE_REL, "rel_alt")]
    if not _has(text, "rel_alt"):  # abs_alt is written beside rel_alt: read it only when it is alone
        heights.append(("abs_alt", RE_ABS, "abs_alt"))
    old_layout = (
        ()
        if per_frame
        else (
            ("baro", RE_BARO, "BAROMETER"),
            ("hb", RE_HB, "Hb"),
            ("h", RE_H, "H.S"),  # the layouts with "H 85.80m" write "H.S" beside it
            ("hs_mps", RE_HS, "H.S"),
        )
    )
    for name, rx, key in (*heights, ("altitude", RE_ALT, "altitude"), *old_layout):
        (col,), cnt = _assign(text, rx, starts, n, key=key)
        if cnt:
            d.fields[name] = col
    (p, r, y), cnt = _assign(text, RE_FPRY, starts, n, groups=(1, 2, 3), key=None if per_frame else "F.PRY")
    if cnt:
        d.fields["pitch_deg"], d.fields["roll_deg"], d.fields["yaw_deg"] = p, r, y
    (p, r, y), cnt = _assign(text, RE_GPRY, starts, n, groups=(1, 2, 3), key=None if per_frame else "G.PRY")
    if cnt:
        d.fields["gimbal_pitch_deg"], d.fields["gimbal_roll_deg"], d.fields["gimbal_yaw_deg"] = p, r, y
    _PRESENT.clear()
    return d


def _gps_conv(v: str | None) -> float:
    if v is None or v == "":
        return 0.0 if v == "" else np.nan
    if v in ("M", "m"):
        return 1.0
    return float(v)


def _first(rx: re.Pattern, text: str, k: int):
    out = []
    for m in rx.finditer(text):
        out.append(m)
        if len(out) >= k:
            break
    return out


def looks_like_srt(head: str) -> bool:
    """Content test: subtitle timecodes, or DJI telemetry fields in numbered entries."""
    head = "\n" + head.lstrip("\ufeff")
    if RE_TIMECODE.search(head):
        return True
    return bool(RE_ENTRY.search(head) and (RE_LAT.search(head) or RE_GPS.search(head) or RE_DATE.search(head)))
