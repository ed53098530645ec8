"""`uavtune run` with a flight log: a generated nadir flight whose DJI subtitle file starts a known
time before the video; the offset found, the truth columns, the summary, and bad logs."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from uavtune.cli import main
from uavtune.io.flightlog import from_srt
from uavtune.synth.nadir import FlightSpec, write_flight
from uavtune.synth.srtlog import srt_text

SHIFT_S = 3.3  # the log time of the video's first frame
FPS = 15.0
CONTRACT = ["frame", "t_s", "vx_mps", "vy_mps", "speed_mps", "heading_deg", "quality", "n_points"]


@pytest.fixture(scope="module")
def dji_flight(tmp_path_factory):
    """flight.mp4 with flight.SRT beside it; the log runs 3.3 s before the video and 2 s after."""
    d = tmp_path_factory.mktemp("dji")
    seconds = 8.0
    tl = np.arange(0.0, SHIFT_S + seconds + 2.0, 1 / 30)
    speed = 5 + 2.5 * np.sin(2 * np.pi * tl / 5.0)
    north = 5 * tl - 2.5 * 5.0 / (2 * np.pi) * np.cos(2 * np.pi * tl / 5.0)
    east = 0.5 * north
    alt = 30 + 2 * np.sin(tl / 3)
    txt = srt_text(tl, east, north, alt, decimals=7)
    (d / "log.SRT").write_text(txt)
    tab = from_srt(d / "log.SRT")
    tv = np.arange(-1 / FPS, seconds + 1e-9, 1 / (4 * FPS))
    pn, pe = tab.track.position(tv + SHIFT_S)
    h = np.interp(tv + SHIFT_S, tab.t, tab.columns["altitude_m"])
    rows = tuple(zip(tv.tolist(), pe.tolist(), (-pn).tolist(), h.tolist(), [10.0] * len(tv), strict=True))
    spec = FlightSpec(width=320, height=180, fps=FPS, n_frames=int(seconds * FPS), track=rows, seed=11)
    write_flight(spec, d / "f", extra={"flight.SRT": txt})
    assert speed.min() > 2  # the flight never hovers
    return d / "f"


def _read(p):
    with open(p, newline="") as f:
        return list(csv.DictReader(f))


def test_auto_offset_finds_the_known_shift(dji_flight, tmp_path, capsys):
    out = tmp_path / "o.csv"
    rc = main(
        [
            "run",
            str(dji_flight / "flight.mp4"),  # flight.SRT beside it, found without --telemetry
            "--pipeline",
            "groundspeed.corners",
            "--camera",
            str(dji_flight / "camera.json"),
            "--telemetry-offset",
            "auto",
            "--csv",
            str(out),
        ]
    )
    err = capsys.readouterr().err
    assert rc == 0, err
    assert "found beside the video" in err
    lag = float(err.split("telemetry offset ")[1].split(" s")[0])
    assert abs(lag - SHIFT_S) < 1 / FPS, err
    rows = _read(out)
    header = list(rows[0].keys())
    assert header[: len(CONTRACT)] == CONTRACT  # the contract's columns first, unchanged
    assert "truth_speed_mps" in header and "truth_t_s" in header
    # the truth is the log read at the frame's interval middle, on the log's clock
    assert float(rows[10]["truth_t_s"]) == pytest.approx(lag + 10 / FPS - 0.5 / FPS, abs=1e-3)  # lag printed to 1 ms
    est = np.array([float(r["speed_mps"]) for r in rows[1:]])
    tru = np.array([float(r["truth_speed_mps"]) for r in rows[1:]])
    assert np.median(np.abs(est - tru) / tru) < 0.02
    summary = [ln for ln in err.splitlines() if "speed error median" in ln]
    assert len(summary) == 1 and "coverage" in summary[0] and "flight.SRT" in summary[0]


def test_offset_in_seconds_and_a_log_too_short(dji_flight, tmp_path, capsys):
    base = [
        "run",
        str(dji_flight / "flight.mp4"),
        "--pipeline",
        "groundspeed.corners",
        "--camera",
        str(dji_flight / "camera.json"),
        "--quiet",
    ]
    out = tmp_path / "o.csv"
    assert main([*base, "--telemetry-offset", str(SHIFT_S), "--csv", str(out)]) == 0
    rows = _read(out)
    assert float(rows[0]["truth_t_s"]) == pytest.approx(SHIFT_S - 0.5 / FPS, abs=1e-5)
    capsys.readouterr()
    # the log ends 2 s after the video: an offset 5 s later leaves the video's end uncovered
    assert main([*base, "--telemetry-offset", str(SHIFT_S + 5)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "flight.SRT" in err and "video runs to" in err
    assert main([*base, "--telemetry-offset", "soon"]) == 2
    assert "--telemetry-offset soon" in capsys.readouterr().err


def test_truth_cells_are_the_log_read_once_per_frame(dji_flight, tmp_path, monkeypatch):
    import uavtune.logtruth as logtruth
    from uavtune.io.csvnum import num
    from uavtune.io.truth import truth_rows

    calls = []

    def counted(tab, t):
        calls.append(len(t))
        return truth_rows(tab, t)

    monkeypatch.setattr(logtruth, "truth_rows", counted)
    out = tmp_path / "o.csv"
    args = ["run", str(dji_flight / "flight.mp4"), "--pipeline", "groundspeed.corners", "--quiet"]
    args += ["--camera", str(dji_flight / "camera.json"), "--telemetry-offset", str(SHIFT_S), "--csv", str(out)]
    assert main(args) == 0
    rows = _read(out)
    assert len(rows) == int(8.0 * FPS) and len(calls) == len(rows)  # one interpolation per frame, not two
    tab = from_srt(dji_flight / "flight.SRT")
    tab.offset_s = SHIFT_S
    for r in rows:  # the cells are the log at the middle of the frame's interval, read independently here
        ref = truth_rows(tab, np.array([int(r["frame"]) / FPS - 0.5 / FPS]))
        assert r["truth_t_s"] == num(float(ref["t_log_s"][0]))
        assert r["truth_speed_mps"] == num(float(ref["speed_mps"][0]))
        assert r["truth_vn_mps"] == num(float(ref["vn_mps"][0])) and r["truth_ve_mps"] == num(float(ref["ve_mps"][0]))


def test_log_without_height_names_the_file(dji_flight, tmp_path, capsys):
    srt = tmp_path / "abs.SRT"
    srt.write_text(
        "1\n00:00:00,000 --> 00:00:20,000\n[latitude: 41.1] [longitude: 2.1] [altitude: 117.0]\n\n"
        "2\n00:00:20,000 --> 00:00:40,000\n[latitude: 41.2] [longitude: 2.1] [altitude: 118.0]\n"
    )
    rc = main(
        ["run", str(dji_flight / "flight.mp4"), "--pipeline", "groundspeed.corners", "--telemetry", str(srt), "--quiet"]
    )
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1
    assert str(srt) in err and "no height above the ground" in err and "sea level" in err
    # with --altitude the height is given and the log still brings its track
    flight = str(dji_flight / "flight.mp4")
    gs = ["--pipeline", "groundspeed.corners", "--quiet"]
    assert (
        main(["run", flight, *gs, "--telemetry", str(srt), "--altitude", "30", "--csv", str(tmp_path / "o.csv")]) == 0
    )
    with open(tmp_path / "o.csv", newline="") as f:
        row = list(csv.DictReader(f))[3]
    assert row["truth_altitude_m"] == "" and float(row["truth_speed_mps"]) > 0


def test_damaged_logs_exit_2(dji_flight, tmp_path, capsys):
    empty = tmp_path / "empty.SRT"
    empty.write_text("")
    bad_ulog = tmp_path / "cut.ulg"
    bad_ulog.write_bytes(b"ULog\x01\x12\x35\x01" + bytes(8))
    for f, expect in ((empty, "empty file"), (bad_ulog, "cut.ulg")):
        rc = main(
            [
                "run",
                str(dji_flight / "flight.mp4"),
                "--pipeline",
                "groundspeed.corners",
                "--telemetry",
                str(f),
                "--quiet",
            ]
        )
        err = capsys.readouterr().err.strip()
        assert rc == 2 and len(err.splitlines()) == 1 and expect in err and "Traceback" not in err


def test_sample_run_summarises_against_its_truth(capsys):
    assert main(["run", "sample:nadir"]) == 0
    line = [ln for ln in capsys.readouterr().err.splitlines() if "speed error median" in ln]
    assert len(line) == 1 and "sample:nadir's truth" in line[0]
    median = float(line[0].split("speed error median ")[1].split(" %")[0])
    assert median < 0.5  # the corners method on its own sample (docs/benchmarks.md: 0.06 %)
