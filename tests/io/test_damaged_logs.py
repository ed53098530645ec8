"""Damaged flight logs: a real log with a block written twice or a corrupt record keeps its good
samples in time order, with values equal to those read independently from the intact file, and
says what it skipped."""

from __future__ import annotations

import numpy as np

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
