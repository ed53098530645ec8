"""FFmpeg's log about a damaged video: counted and said in one line, not a screen of packets."""

import os
import re
import subprocess
import sys

import numpy as np

from uavtune.io.ffmpeg_log import captured_stderr, ffmpeg_summarised, summary
from uavtune.synth.nadir import FlightSpec, write_flight

PACKET = "[h264 @ 0x55d0c1a2b3c0] error while decoding MB 29 16, bytestream -8"


def test_summary_counts_ffmpegs_lines_and_passes_the_others():
    lines = [PACKET, "[h264 @ 0x55d0c1a2b3c0] Invalid NAL unit size (0 > 1092).", "", "thread 'main' panicked"]
    line, other = summary(lines, "clip.mp4")
    assert line.startswith("clip.mp4: FFmpeg reported 2 problem(s) while decoding it (first: error while decoding MB")
    assert "@ 0x" not in line
    assert other == ["thread 'main' panicked"]
    assert summary(["just a line"], "clip.mp4") == (None, ["just a line"])


def test_a_runs_compiled_output_is_summarised_and_pythons_own_keeps_its_place(capfd, monkeypatch):
    monkeypatch.delenv("OPENCV_FFMPEG_LOGLEVEL", raising=False)
    monkeypatch.delenv("OPENCV_FFMPEG_DEBUG", raising=False)
    said = []
    with ffmpeg_summarised("clip.mp4", said.append):
        for _ in range(3):
            os.write(2, (PACKET + "\n").encode())
        print("python's own line", file=sys.stderr)
        os.write(2, b"another library's line\n")
    err = capfd.readouterr().err
    assert "@ 0x" not in err
    assert err.splitlines() == ["python's own line", "another library's line"]
    assert len(said) == 1 and said[0].startswith("clip.mp4: FFmpeg reported 3 problem(s)")


def test_opencvs_own_switch_leaves_ffmpegs_log_whole(capfd, monkeypatch):
    monkeypatch.setenv("OPENCV_FFMPEG_LOGLEVEL", "16")
    said = []
    with ffmpeg_summarised("clip.mp4", said.append):
        os.write(2, (PACKET + "\n").encode())
    assert capfd.readouterr().err.splitlines() == [PACKET] and said == []


def test_captured_lines_lose_the_prefix_and_keep_it_raw():
    out, raw = [], []
    with captured_stderr(out, raw):
        os.write(2, (PACKET + "\n\n").encode())
    assert out == ["error while decoding MB 29 16, bytestream -8"] and raw == [PACKET]


def test_a_damaged_video_gets_one_line_from_ffmpeg_and_its_summary(tmp_path):
    """A video whose packets are damaged in 30 places (FFmpeg logs hundreds of lines about it):
    `uavtune run` goes through it and says so in one line that names the file."""
    write_flight(FlightSpec(width=480, height=270, fps=30.0, n_frames=24, altitude_m=30.0, seed=5), tmp_path / "f")
    data = bytearray((tmp_path / "f" / "flight.mp4").read_bytes())
    rng = np.random.default_rng(0)
    for i in rng.integers(len(data) // 4, len(data) - 2000, 30):
        data[i : i + 40] = bytes(40)
    video = tmp_path / "damaged.mp4"
    video.write_bytes(bytes(data))
    env = {k: v for k, v in os.environ.items() if not k.startswith("OPENCV_FFMPEG")}
    cmd = [sys.executable, "-m", "uavtune.cli", "run", str(video), "--pipeline", "groundspeed.corners"]
    p = subprocess.run([*cmd, "--altitude", "30"], capture_output=True, text=True, env=env)
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 0, p.stderr
    assert not [ln for ln in lines if "@ 0x" in ln], p.stderr
    ff = [ln for ln in lines if "FFmpeg reported" in ln]
    assert len(ff) == 1 and ff[0].startswith(f"uavtune: warning: {video}: FFmpeg reported"), p.stderr
    assert re.match(r"\d+ frames processed, \d+ with an estimate", lines[0]), p.stderr
    # without the summary FFmpeg's own lines are there to see: the damage is real, not assumed
    debug = dict(env, OPENCV_FFMPEG_DEBUG="1")
    p = subprocess.run([*cmd, "--altitude", "30"], capture_output=True, text=True, env=debug)
    assert p.returncode == 0 and len((p.stdout + p.stderr).splitlines()) > 20
