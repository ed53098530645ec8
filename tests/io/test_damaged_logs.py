"""Damaged flight logs: a real log with a block written twice or a corrupt record keeps its good
samples in time order, with values equal to those read independently from the intact file, and
says what it skipped."""

from __future__ import annotations

import numpy as np
import pytest

from uavtune.io.flightlog import load_any
from uavtune.io.telemetry import in_time_order

ULOG = "telemetry/px4_ulog/sample_log_small.ulg"


def test_in_time_order_keeps_the_longest_increasing_run():
    # a time that jumps ahead costs itself, not everything after it
    assert in_time_order([0, 1, 2, 100, 3, 4, 5]).tolist() == [0, 1, 2, 4, 5, 6]
    # a block written twice: the first copy is kept
    assert in_time_order([0, 1, 2, 3, 1, 2, 3, 4, 5]).tolist() == [0, 1, 2, 3, 7, 8]
    # repeated times and NaN: the first of each time
    assert in_time_order([0, np.nan, 1, 1, 2]).tolist() == [0, 2, 4]
    assert in_time_order([3.0, 4.0]).tolist() == [0, 1]


def test_ulog_with_a_block_written_twice_keeps_its_records_in_time_order(public_data, tmp_path, capsys):
    from pyulog import ULog

    src = public_data(ULOG)
    raw = src.read_bytes()
    a, n = len(raw) * 2 // 3, len(raw) // 7
    dup = tmp_path / "dup.ulg"
    dup.write_bytes(raw[: a + n] + raw[a:])  # the block [a, a + n) twice
    tab = load_any(dup)
    assert np.all(np.diff(tab.t) > 0)
    # every sample is a vehicle_local_position record of the intact file, with its own values
    u = ULog(str(src), ["vehicle_local_position"])
    lp = u.get_dataset("vehicle_local_position").data
    t_ref = (lp["timestamp"] - u.start_timestamp) / 1e6
    k = np.searchsorted(t_ref, tab.t)
    assert np.all(k < len(t_ref)) and np.allclose(t_ref[k], tab.t, atol=1e-9)
    assert np.allclose(tab.columns["altitude_m"], lp["dist_bottom"][k], atol=1e-6)
    assert len(tab) >= len(t_ref) - 2  # the repeated copy adds nothing; at most a cut record is lost
    # the time base of the yaw is the attitude's own: interpolated on its records in time order
    assert np.all(np.abs(tab.columns["yaw_deg"]) <= 180.0)
    assert any("out of time order skipped" in note for note in tab.notes)
    assert capsys.readouterr().out == ""  # pyulog's complaints are not printed on stdout


def test_ulog_records_with_a_time_far_ahead_cost_only_themselves(public_data, tmp_path):
    """A record whose timestamp is damaged to lie far ahead of the rest is dropped, and the records
    after it are kept (the reader does not stop at the first time that goes backwards)."""
    from pyulog import ULog

    src = public_data(ULOG)
    u = ULog(str(src), ["vehicle_local_position"])
    lp = u.get_dataset("vehicle_local_position").data
    n_ref = len(lp["timestamp"])
    raw = bytearray(src.read_bytes())
    # the 100th vehicle_local_position record: a data message (type 'D', the msg_id its
    # subscription, an 'A' message, gave the topic) whose first field is the 8-byte timestamp
    name = b"vehicle_local_position"
    i = raw.find(name)
    while int.from_bytes(raw[i - 6 : i - 4], "little") != 3 + len(name) or raw[i - 4] != ord("A"):
        i = raw.find(name, i + 1)
    head = b"D" + bytes(raw[i - 2 : i]) + int(lp["timestamp"][100]).to_bytes(8, "little")
    at = raw.find(head) + 3
    assert at > 3
    raw[at + 5] ^= 0x40  # 2**46 us: about two years ahead
    bad = tmp_path / "far.ulg"
    bad.write_bytes(bytes(raw))
    tab = load_any(bad)
    assert np.all(np.diff(tab.t) > 0) and tab.t[-1] < 10.0
    assert len(tab) >= n_ref - 2


# -- ArduPilot DataFlash: no checksum, so a damaged record reads as numbers ---------------------------


def _dataflash(tmp_path, name="a.bin", n=50):
    pytest.importorskip("pymavlink", reason="the 'ardupilot' extra (pymavlink) is not installed")
    from tests.io.test_ardupilot import write_dataflash

    return write_dataflash(tmp_path / name, n=n)


GPS_SIZE = 3 + 8 + 1 + 4 + 4 + 4 + 4  # header, TimeUS, Status, Lat, Lng, Spd, GCrs


def _gps_record(data: bytes, i: int) -> int:
    """Offset of the i-th GPS record (type 130) of a file written by write_dataflash."""
    at = -1
    for _ in range(i + 1):
        at = data.find(b"\xa3\x95\x82", at + 1)
    return at


def test_dataflash_record_with_a_damaged_time_is_dropped_not_spread_over_the_table(tmp_path, capfd):
    p = _dataflash(tmp_path)
    data = bytearray(p.read_bytes())
    at = _gps_record(bytes(data), 20)
    data[at + 3 + 7] ^= 0x40  # TimeUS's top byte: 1.4e5 years ahead
    p.write_bytes(bytes(data))
    tab = load_any(p)
    # the 49 good GPS records (5 s + 0.2 s each, record 20 gone), nothing past the log's 14.8 s
    want = np.delete(5.0 + 0.2 * np.arange(50), 20)
    assert len(tab) == 49 and np.allclose(tab.t, want)
    assert any("1 damaged message(s) dropped" in note for note in tab.notes)
    out, err = capfd.readouterr()
    assert out == "" and err == ""


def test_dataflash_value_out_of_range_is_dropped(tmp_path):
    import struct

    p = _dataflash(tmp_path)
    data = bytearray(p.read_bytes())
    at = _gps_record(bytes(data), 7)
    struct.pack_into("<i", data, at + 3 + 9, 2_000_000_000)  # Lat 200 deg: not a latitude
    p.write_bytes(bytes(data))
    tab = load_any(p)
    assert len(tab) == 49 and 5.0 + 7 * 0.2 not in np.round(tab.t, 6)
    assert np.all(np.abs(tab.columns["lat_deg"] - 47.0) < 0.01)
    assert any("damaged message(s) dropped" in note and "gps" in note for note in tab.notes)


def test_dataflash_forward_range_finder_is_not_the_height(tmp_path):
    """RFND.Orient 25 is a downward range finder; one facing forward (0) measures an obstacle, not
    the height, and the height comes from CTUN (above home) instead."""
    import struct

    pytest.importorskip("pymavlink", reason="the 'ardupilot' extra (pymavlink) is not installed")
    from tests.io.test_ardupilot import _fmt

    out = bytearray(_fmt(128, "FMT", "BBnNZ", "Type,Length,Name,Format,Columns", 89))
    out += _fmt(130, "GPS", "QBLLff", "TimeUS,Status,Lat,Lng,Spd,GCrs", 3 + 25)
    out += _fmt(132, "CTUN", "Qf", "TimeUS,Alt", 3 + 12)
    out += _fmt(133, "RFND", "QBfB", "TimeUS,Instance,Dist,Orient", 3 + 14)
    for i in range(30):
        us = 1_000_000 + i * 100_000
        out += b"\xa3\x95\x82" + struct.pack("<QBiiff", us, 3, 470000000, 80000000, 5.0, 0.0)
        out += b"\xa3\x95\x84" + struct.pack("<Qf", us, 25.0)
        out += b"\xa3\x95\x85" + struct.pack("<QBfB", us, 0, 3.5, 0)  # facing forward
    p = tmp_path / "fwd.bin"
    p.write_bytes(bytes(out))
    tab = load_any(p)
    assert np.allclose(tab.columns["altitude_m"], 25.0)
    assert "above home" in tab.height_ref


@pytest.mark.parametrize(
    ("letter", "lat_written", "lat_deg"), [("i", 470001234, 47.0001234), ("L", 470001234, 47.0001234)]
)
def test_dataflash_latitude_unit_follows_the_format_letter(tmp_path, letter, lat_written, lat_deg):
    """An old log writes Lat / Lng as plain integers (format ``i``, 1e-7 deg), a newer one as ``L``
    (scaled by pymavlink): both read in degrees."""
    import struct

    pytest.importorskip("pymavlink", reason="the 'ardupilot' extra (pymavlink) is not installed")
    from tests.io.test_ardupilot import _fmt

    out = bytearray(_fmt(128, "FMT", "BBnNZ", "Type,Length,Name,Format,Columns", 89))
    out += _fmt(130, "GPS", f"QB{letter}{letter}ff", "TimeUS,Status,Lat,Lng,Spd,GCrs", 3 + 25)
    for i in range(10):
        out += b"\xa3\x95\x82" + struct.pack("<QBiiff", 1_000_000 + i * 100_000, 3, lat_written, 80000000, 5.0, 0.0)
    p = tmp_path / f"gps_{letter}.bin"
    p.write_bytes(bytes(out))
    tab = load_any(p)
    assert np.allclose(tab.columns["lat_deg"], lat_deg, atol=1e-9)
    assert np.allclose(tab.columns["lon_deg"], 8.0, atol=1e-9)


# -- DJI subtitles -----------------------------------------------------------------------------------

SRT = "telemetry/dji_srt/p4_rtk.SRT"


def _same_table(a, b):
    assert np.array_equal(a.t, b.t)
    for k in ("altitude_m", "lat_deg", "lon_deg", "yaw_deg"):
        assert np.allclose(a.columns[k], b.columns[k], atol=1e-9), k


@pytest.mark.parametrize("variant", ["cr", "utf16", "utf16-be"])
def test_srt_line_ends_and_encodings_read_as_the_original(public_data, tmp_path, variant):
    src = public_data(SRT)
    text = src.read_bytes().decode("utf-8").replace("\r\n", "\n")
    data = {
        "cr": text.replace("\n", "\r").encode(),
        "utf16": text.encode("utf-16"),  # with its byte-order mark
        "utf16-be": b"\xfe\xff" + text.replace("\n", "\r\n").encode("utf-16-be"),
    }[variant]
    p = tmp_path / f"{variant}.SRT"
    p.write_bytes(data)
    tab = load_any(p)
    assert tab.kind == "srt" and len(tab) == 55
    _same_table(tab, load_any(src))
    assert tab.columns["altitude_m"][54] == pytest.approx(85.80)  # entry 55: "H 85.80m"


@pytest.mark.parametrize("timecode", ["00:08:20,000", "00:00:02,000", "00:00:19,000"])
def test_srt_one_damaged_timecode_costs_only_its_entry(public_data, tmp_path, timecode):
    """Entry 21 (00:00:20,000) with its timecode jumping ahead, back, or repeating the one before:
    that entry is skipped, the 34 after it are kept with their own values."""
    src = public_data(SRT)
    text = src.read_text(encoding="utf-8")
    assert "\n21\n00:00:20,000 -->" in text
    p = tmp_path / "one_bad.SRT"
    p.write_text(text.replace("\n21\n00:00:20,000 -->", f"\n21\n{timecode} -->"), encoding="utf-8")
    tab, ref = load_any(p), load_any(src)
    assert len(tab) == 54
    assert np.array_equal(tab.t, np.delete(ref.t, 20))
    assert np.allclose(tab.columns["altitude_m"], np.delete(ref.columns["altitude_m"], 20))
    assert np.allclose(tab.columns["lat_deg"], np.delete(ref.columns["lat_deg"], 20))
    assert any(note.startswith("1 of 55 entries") and "entry 21" in note for note in tab.notes)


@pytest.mark.parametrize("height", ["99999.00", "-5000.00", "985.60"])
def test_srt_height_damaged_in_one_entry_is_interpolated_not_used(public_data, tmp_path, height):
    """Entry 21 of p4_rtk.SRT reads "H 85.60m" between 85.56 and 85.65: a damaged digit there is
    not a 100 m climb and back in two seconds; it is replaced by its neighbours' interpolation."""
    src = public_data(SRT)
    text = src.read_text(encoding="utf-8")
    entries = text.split("\n\n")
    assert entries[20].startswith("21\n") and "H 85.60m" in entries[20]
    entries[20] = entries[20].replace("H 85.60m", f"H {height}m")
    p = tmp_path / "spike.SRT"
    p.write_text("\n\n".join(entries), encoding="utf-8")
    tab = load_any(p)
    assert len(tab) == 55
    assert tab.columns["altitude_m"][20] == pytest.approx((85.56 + 85.65) / 2, abs=1e-6)
    assert tab.columns["altitude_m"][19] == pytest.approx(85.56) and tab.columns["altitude_m"][21] == pytest.approx(
        85.65
    )
    assert any("1 h height(s)" in note and "entry 21" in note for note in tab.notes)


def test_ulog_range_finder_is_the_downward_instance_and_its_valid_readings():
    from uavtune.io.ulog import downward_range

    t = np.arange(6) * 100_000
    forward = {"timestamp": t, "current_distance": np.full(6, 7.5), "orientation": np.zeros(6, int)}
    down = {
        "timestamp": t,
        "current_distance": np.array([12.0, 12.5, 0.05, 13.0, 40.0, 13.5]),
        "orientation": np.full(6, 25),
        "min_distance": np.full(6, 0.1),
        "max_distance": np.full(6, 35.0),
        "signal_quality": np.array([100, 100, 100, 0, 100, -1]),
    }
    got = downward_range([(1, down), (0, forward)])
    # the forward-facing one (multi-id 0) measures no height; below min, above max and quality 0 go
    assert got["current_distance"].tolist() == [12.0, 12.5, 13.5]
    assert got["timestamp"].tolist() == [0, 100_000, 500_000]
    assert downward_range([(0, forward)]) is None
    legacy = {"timestamp": t, "current_distance": np.linspace(5, 6, 6)}  # no orientation field: taken as down
    assert downward_range([(0, legacy)])["current_distance"].tolist() == legacy["current_distance"].tolist()
