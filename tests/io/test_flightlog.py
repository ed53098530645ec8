"""Flight-log readers on text written here: the GPS order rule, the track speed, the offset."""

from __future__ import annotations

import numpy as np
import pytest

from uavtune.errors import UserError
from uavtune.io.flightlog import load_any, metres_per_degree, sniff, srt_beside
from uavtune.io.srt import parse_srt
from uavtune.io.truth import estimate_offset
from uavtune.synth.srtlog import srt_text

OLD = """1
00:00:01,000 --> 00:00:02,000
HOME(149.0251,-20.2532) 2017.8.5 14:11:51
GPS(149.0251,-20.2533,16) Hb:1.9 Hs:1.9
ISO:100 TV:60 EV: 0 IR:F2.8

2
00:00:02,000 --> 00:00:03,000
HOME(149.0251,-20.2532) 2017.8.5 14:11:52
GPS(149.0253,-20.2534,16) Hb:2.5 Hs:2.5
ISO:100 TV:60 EV: 0 IR:F2.8
"""

MATRICE = """1\r
00:00:00,000 --> 00:00:01,000\r
2022.06.21 16:06:17\r
GPS(36.6146,-6.1120,0.0M) BAROMETER:0.3M\r
\r
2\r
00:00:01,000 --> 00:00:02,000\r
2022.06.21 16:06:18\r
GPS(36.6147,-6.1121,0.0M) BAROMETER:0.8M\r
"""


def test_old_format_gps_is_longitude_first(tmp_path):
    p = tmp_path / "old.SRT"
    p.write_text(OLD)
    d = parse_srt(p)
    assert d.gps_order == "lon,lat"
    assert d.field("lat_deg").tolist() == [-20.2533, -20.2534]
    assert d.field("lon_deg").tolist() == [149.0251, 149.0253]
    tab = load_any(p)
    assert tab.t.tolist() == [1.0, 2.0]
    assert tab.columns["altitude_m"].tolist() == [1.9, 2.5]  # Hb
    assert "Hb" in tab.height_ref


def test_gps_with_an_altitude_in_metres_is_latitude_first(tmp_path):
    p = tmp_path / "m300.srt"
    p.write_bytes(MATRICE.encode())
    d = parse_srt(p)
    assert d.gps_order == "lat,lon"
    assert d.field("lat_deg").tolist() == [36.6146, 36.6147]
    assert d.field("lon_deg").tolist() == [-6.1120, -6.1121]
    assert load_any(p).columns["altitude_m"].tolist() == [0.3, 0.8]


def test_recognised_by_content_not_name(tmp_path):
    p = tmp_path / "log.txt"
    p.write_text(OLD)
    assert sniff(p) == "srt"
    c = tmp_path / "tel.srt"
    c.write_text("t_s,altitude_m\n0,10\n1,11\n")
    assert sniff(c) == "csv"
    assert load_any(c).kind == "csv"
    b = tmp_path / "flight.txt"
    b.write_bytes(b"\xa3\x95\x80\x80" + bytes(60))
    assert sniff(b) == "dataflash"  # an ArduPilot DataFlash header, whatever the name
    with pytest.raises(UserError) as e:
        load_any(b)
    assert str(b) in str(e.value) and "\n" not in str(e.value)


def test_srt_found_beside_the_video(tmp_path):
    v = tmp_path / "DJI_0001.MP4"
    v.write_bytes(b"")
    assert srt_beside(v) is None
    (tmp_path / "DJI_0001.SRT").write_text(OLD)
    assert srt_beside(v) == str(tmp_path / "DJI_0001.SRT")


def _quantised_track(decimals: int, rate: float, seconds: float = 60.0):
    t = np.arange(0.0, seconds, 1.0 / rate)
    speed = 8.0 + 2.0 * np.sin(2 * np.pi * t / 30.0)
    north = 8.0 * t - 2.0 * 30.0 / (2 * np.pi) * np.cos(2 * np.pi * t / 30.0)  # its integral
    east = 0.3 * north
    return t, north, east, np.full_like(t, 50.0), np.hypot(speed, 0.3 * speed)


@pytest.mark.parametrize("decimals,rate,tol", [(6, 30.0, 0.1), (5, 50.0, 0.15), (6, 1.0, 0.15)])
def test_track_speed_survives_quantisation(tmp_path, decimals, rate, tol):
    """Positions printed with 5-6 decimals (1.1 / 0.11 m steps): differencing neighbours would be
    metres per second off; the smoothed track is within ``tol`` m/s of the true speed."""
    t, north, east, alt, true_speed = _quantised_track(decimals, rate)
    p = tmp_path / "q.SRT"
    p.write_text(srt_text(t, east, north, alt, decimals=decimals))
    tab = load_any(p)
    vn, ve = tab.velocity_at(t)
    inner = slice(int(10 * rate), int(50 * rate))
    err = np.abs(np.hypot(vn, ve)[inner] - true_speed[inner])
    assert np.median(err) < tol
    if rate > 10:  # differencing the printed positions is far worse at a high rate
        mn, me = metres_per_degree(47.0)
        dn, de = np.diff(tab.columns["lat_deg"]) * mn, np.diff(tab.columns["lon_deg"]) * me
        naive = np.hypot(dn, de) * rate
        assert np.median(np.abs(naive[inner] - true_speed[1:][inner])) > 5 * np.median(err)


def test_offset_seconds_reads_the_log_later(tmp_path):
    p = tmp_path / "tel.csv"
    p.write_text("t_s,altitude_m\n" + "".join(f"{k},{10 + k}\n" for k in range(11)))
    tab = load_any(p)
    tab.offset_s = 2.5
    assert tab.at(0.0).altitude_m == pytest.approx(12.5)
    with pytest.raises(UserError, match="video runs to 9.00 s"):
        tab.check_covers(0.0, 9.0)


def test_estimate_offset_finds_a_known_shift():
    """The log's speed / height, sampled at video times shifted by 3.37 s plus noise, gives back the shift."""
    from uavtune.io.telemetry import TelemetryTable

    t = np.arange(0.0, 40.0, 0.1)
    vn = 5 + 2 * np.sin(t / 2.1) + np.sin(t * 1.3)
    tab = TelemetryTable("x.srt", t, {"vn_mps": vn, "ve_mps": 0 * t, "altitude_m": np.full_like(t, 20.0)})
    tab.kind = "srt"
    tv = np.arange(0.0, 15.0, 1 / 30)
    rng = np.random.default_rng(1)
    rate = np.interp(tv + 3.37, t, vn) / 20.0 * (1 + 0.02 * rng.standard_normal(len(tv)))
    fit = estimate_offset(tab, tv, rate, 1 / 30)
    assert abs(fit.lag_s - 3.37) < 1 / 30
    assert fit.r > 0.9 and fit.runner_up_r < fit.r


def test_metres_per_degree_wgs84():
    n, e = metres_per_degree(0.0)
    assert n == pytest.approx(110574.3, abs=1.0)  # meridian degree at the equator
    assert e == pytest.approx(111319.5, abs=1.0)
    n, e = metres_per_degree(60.0)
    assert e == pytest.approx(55800.0, rel=2e-3)


def test_one_per_second_subtitles_hold_over_the_first_second(tmp_path):
    """The 1 Hz layouts' first entry is shown from 00:00:01: a video from 0 s is covered (each
    entry holds for its interval), one starting 1.5 s before it is not."""
    p = tmp_path / "old.SRT"
    p.write_text(OLD)
    tab = load_any(p)
    tab.check_covers(0.0, 3.0)
    with pytest.raises(UserError, match="video starts at"):
        tab.offset_s = -1.5
        tab.check_covers(0.0, 1.0)


@pytest.mark.parametrize("name,kind", [("f.ulg", "PX4 ULog"), ("f.BIN", "ArduPilot DataFlash"), ("f.tlog", "MAVLink")])
def test_a_file_named_as_a_binary_log_but_holding_none_says_what_it_is_not(tmp_path, name, kind):
    p = tmp_path / name
    p.write_bytes(b"t_s,garbage\n0,1\n")
    with pytest.raises(UserError) as e:
        load_any(p)
    msg = str(e.value)
    assert str(p) in msg and f"not a {kind}" in msg.replace("not an ", "not a ") and "\n" not in msg


DIALOGUE = "1\n00:00:00,000 --> 00:00:00,500\nHello there\n\n2\n00:00:00,500 --> 00:00:01,000\nA drone!\n"


def test_subtitles_without_telemetry_beside_a_video_are_not_its_log(tmp_path, capsys):
    """A film's subtitles beside the video are no flight log: the run goes on without them; named
    with --telemetry, they are refused in one line that names the file."""
    import cv2

    from uavtune.cli import main

    v = tmp_path / "clip.mp4"
    w = cv2.VideoWriter(str(v), cv2.VideoWriter_fourcc(*"mp4v"), 10.0, (160, 120))
    rng = np.random.default_rng(0)
    for _ in range(10):
        w.write(rng.integers(0, 255, (120, 160, 3), dtype=np.uint8))
    w.release()
    (tmp_path / "clip.srt").write_text(DIALOGUE)
    run = ["run", str(v), "--pipeline", "groundspeed.corners", "--altitude", "30", "--quiet"]
    assert main([*run, "--csv", str(tmp_path / "a.csv")]) == 0
    assert "truth_speed_mps" not in (tmp_path / "a.csv").read_text().splitlines()[0]
    capsys.readouterr()
    assert main(run[:-3] + ["--quiet"]) == 2  # no height: the error asks for one, it does not blame the subtitles
    err = capsys.readouterr().err
    assert "--altitude" in err and "clip.srt" not in err
    assert main([*run, "--telemetry", str(tmp_path / "clip.srt")]) == 2
    err = capsys.readouterr().err.strip()
    assert "clip.srt" in err and "holds no telemetry" in err and "\n" not in err
