"""Fault injection against the command line: every hostile input or fault ends in exit 2 (or 128 +
the signal), exactly one line on stderr, no traceback, and every file the user had byte-identical
afterwards (no stray temporary file beside it either)."""

from __future__ import annotations

import errno
import json
import os
import signal
import struct
import subprocess
import sys
import time
import zlib
from pathlib import Path

import cv2
import numpy as np
import pytest

from uavtune.cli import main

PY = sys.executable


def snapshot(folder: Path) -> dict[str, bytes]:
    """Every regular file under ``folder`` (hidden ones too) and its bytes."""
    return {
        str(p.relative_to(folder)): p.read_bytes()
        for p in sorted(folder.rglob("*"))
        if p.is_file() and not p.is_symlink()
    }


def expect_one_line(rc, err: str, code: int = 2, *, contains: str = "") -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc == code, err
    assert "Traceback" not in err, err
    assert len(lines) == 1, err
    if contains:
        assert contains in lines[0], lines[0]
    return lines[0]


def run_cli(argv, capsys) -> tuple[int, str]:
    try:
        rc = main([str(a) for a in argv])
    except SystemExit as e:  # argparse
        rc = e.code
    return rc, capsys.readouterr().err


def fault(argv, user, capsys, *, contains: str = "", code: int = 2) -> str:
    before = snapshot(user)
    rc, err = run_cli(argv, capsys)
    line = expect_one_line(rc, err, code, contains=contains)
    assert snapshot(user) == before
    return line


RUN = ["run", "img.png", "--pipeline", "groundspeed.corners", "--altitude", "40"]


# -- shapes ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("shape", [(100, 1), (1, 100), (1, 1)])
def test_a_frame_of_one_pixel_a_side_is_refused(at, capsys, shape):
    cv2.imwrite("line.png", np.zeros(shape + (3,), np.uint8))
    line = fault(["run", "line.png", "--pipeline", "groundspeed.corners", "--altitude", "40"], at, capsys)
    assert f"{shape[1]}x{shape[0]} px" in line and "at least 16" in line


# -- deep JSON, huge numbers ----------------------------------------------------------------------
DEEP = "[" * 50000 + "]" * 50000


@pytest.mark.parametrize(
    "argv",
    [
        RUN + ["--preset", "deep.json"],
        ["presets", "validate", "deep.json"],
        RUN + ["--camera", "deep.json"],
        ["run", "img.png", "--pipeline", "runway", "--reference", "img.png", "--runway", "deep.json"],
    ],
    ids=["preset", "validate", "camera", "runway"],
)
def test_deeply_nested_json_is_refused_in_one_line(at, capsys, argv):
    (at / "deep.json").write_text('{"schema": 1, "pipeline": "groundspeed.corners", "params": ' + DEEP + "}")
    fault(argv, at, capsys, contains="nested more than 64 levels")


def test_deeply_nested_yaml_camera_is_refused(at, capsys):
    (at / "cam.yaml").write_text("width: " + DEEP + "\n")
    fault(RUN + ["--camera", "cam.yaml"], at, capsys, contains="nested")


def test_a_5000_digit_integer_in_a_preset_or_set_is_refused(at, capsys):
    digits = "9" * 5000
    (at / "big.json").write_text(
        '{"schema": 1, "pipeline": "groundspeed.corners", "params": {"max_corners": ' + digits + "}}"
    )
    assert "5000 digits" in fault(["presets", "validate", "big.json"], at, capsys)
    fault(RUN + ["--set", f"max_corners={digits}"], at, capsys, contains="max_corners")
    fault(RUN + ["--set", "max_corners=1e400"], at, capsys, contains="max_corners")


def test_a_text_file_over_the_size_limit_is_refused_before_reading(at, capsys, monkeypatch):
    monkeypatch.setenv("UAVTUNE_MAX_TEXT_MB", "0.001")
    (at / "p.json").write_text('{"schema": 1, "pipeline": "groundspeed.corners", "note": "' + "x" * 5000 + '"}')
    fault(["presets", "validate", "p.json"], at, capsys, contains="over the limit")


# -- outputs the OS refuses -----------------------------------------------------------------------
@pytest.mark.parametrize(
    "target",
    ["a" * 300 + ".csv", "/proc/uavtune-test.csv", "/sys/uavtune-test.csv", "img.png/x.csv"],
    ids=["name-too-long", "proc", "sys", "under-a-file"],
)
def test_an_output_the_file_system_refuses_is_one_line(at, capsys, target):
    fault(RUN + ["--csv", target], at, capsys, contains="--csv")
    fault(RUN + ["--rrd", target.replace(".csv", ".rrd")], at, capsys, contains="--rrd")


def test_a_name_just_under_the_limit_is_written(at, capsys):
    name = "b" * 251 + ".csv"  # the temporary file's name is longer: it is cut, the output is not
    rc, err = run_cli(RUN + ["--csv", name, "--quiet"], capsys)
    assert rc == 0, err
    assert (at / name).read_text().startswith("frame,")
    assert [p.name for p in at.iterdir() if p.name.startswith(".")] == []


# -- ports, hosts ---------------------------------------------------------------------------------
@pytest.mark.parametrize("argv", [["view", "x.rrd", "--port", "99999"], ["serve", "--port", "99999"]])
def test_a_port_out_of_range_is_refused_by_the_parser(at, capsys, argv):
    fault(argv, at, capsys, contains="0..65535")


@pytest.mark.parametrize("host", ["256.1.1.1", "8.8.8.8", "::ffff:1.2.3.400"])
def test_a_host_that_cannot_be_bound_fails_at_once(at, capsys, host):
    t0 = time.monotonic()
    fault(["serve", "--host", host, "--port", "0"], at, capsys, contains=f"--host {host}")
    assert time.monotonic() - t0 < 10


# -- special files --------------------------------------------------------------------------------
def test_a_fifo_as_source_or_any_input_is_refused_without_opening_it(at):
    os.mkfifo(at / "feed.mp4")
    os.mkfifo(at / "feed.csv")
    before = snapshot(at)
    for argv in (
        ["run", "feed.mp4", "--pipeline", "groundspeed.corners", "--altitude", "40"],
        RUN[:4] + ["--telemetry", "feed.csv"],
        RUN + ["--camera", "feed.csv"],
        RUN + ["--preset", "feed.csv"],
        ["presets", "validate", "feed.csv"],
    ):
        p = subprocess.run([PY, "-m", "uavtune.cli", *argv], cwd=at, capture_output=True, text=True, timeout=60)
        expect_one_line(p.returncode, p.stderr, contains="is a FIFO")
    assert snapshot(at) == before


# -- decompression bombs --------------------------------------------------------------------------
def _png_bomb(path: Path, side: int) -> None:
    """A grey PNG of ``side`` x ``side`` zeros: a few hundred kB that decode to side**2 bytes."""
    c = zlib.compressobj(9)
    row = b"\x00" * (side + 1)
    data = b"".join(c.compress(row) for _ in range(side)) + c.flush()

    def chunk(kind: bytes, body: bytes) -> bytes:
        return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))

    ihdr = struct.pack(">IIBBBBB", side, side, 8, 0, 0, 0, 0)
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", data) + chunk(b"IEND", b""))


def test_a_20000_px_png_reference_is_refused_in_constant_memory(at):
    _png_bomb(at / "bomb.png", 20000)
    assert (at / "bomb.png").stat().st_size < 2_000_000
    for argv in (
        ["run", "img.png", "--pipeline", "runway", "--reference", "bomb.png"],
        ["run", "bomb.png", "--pipeline", "groundspeed.corners", "--altitude", "40"],
    ):
        proc = subprocess.Popen(
            [PY, "-m", "uavtune.cli", *argv], cwd=at, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True
        )
        err = proc.stderr.read()
        _, status, usage = os.wait4(proc.pid, 0)
        proc.returncode = os.waitstatus_to_exitcode(status)
        expect_one_line(proc.returncode, err, contains="20000x20000 px")
        assert usage.ru_maxrss * 1024 < 1 << 30, f"peak RSS {usage.ru_maxrss / 1024:.0f} MB"


def test_the_pixel_limit_is_declared_and_overridable(at, capsys, monkeypatch):
    monkeypatch.setenv("UAVTUNE_MAX_PIXELS", "10000")
    fault(RUN, at, capsys, contains="UAVTUNE_MAX_PIXELS")
    monkeypatch.setenv("UAVTUNE_MAX_PIXELS", "20000")
    rc, err = run_cli(RUN + ["--quiet"], capsys)
    assert rc == 0, err


# -- physical validation --------------------------------------------------------------------------
@pytest.mark.parametrize("alt", ["-40", "0", "nan", "inf"])
def test_telemetry_altitude_must_be_a_height_above_ground(at, capsys, alt):
    (at / "bad.csv").write_text(f"t_s,altitude_m\n0,40\n50,{alt}\n100,40\n")
    line = fault(RUN[:4] + ["--telemetry", "bad.csv"], at, capsys, contains="bad.csv: line 3, column altitude_m")
    assert alt in line


@pytest.mark.parametrize(
    "flags,what",
    [
        (["--altitude", "inf"], "--altitude"),
        (["--altitude", "nan"], "--altitude"),
        (["--altitude", "-3"], "--altitude"),
        (["--fps", "1e-300"], "--fps"),
        (["--fps", "inf"], "--fps"),
        (["--fps", "1e300"], "--fps"),
    ],
)
def test_absurd_altitude_or_frame_rate_is_refused(at, capsys, flags, what):
    fault(RUN[:4] + ["--altitude", "40"] + flags, at, capsys, contains=what)


@pytest.mark.parametrize(
    "cam,contains",
    [
        ({"fx": 50, "fy": 50, "cx": 80, "cy": 60, "dist": [0.1, 0.0, 0.0]}, "3 coefficients"),
        ({"fx": 0, "fy": 50, "cx": 80, "cy": 60}, "fx = 0"),
        ({"fx": -5, "fy": 50, "cx": 80, "cy": 60}, "fx = -5"),
        ({"fx": 50, "fy": 50, "cx": 80, "cy": 60, "dist": [0.1, 0, 0, 0, 0, 0.2]}, "6 coefficients"),
    ],
)
def test_a_camera_that_makes_no_physical_sense_is_refused(at, capsys, cam, contains):
    (at / "cam.json").write_text(json.dumps({"width": 160, "height": 120, **cam}))
    fault(RUN + ["--camera", "cam.json"], at, capsys, contains=contains)


def test_detector_boxes_no_frame_can_hold_are_dropped_and_counted():
    from uavtune.pipelines.neighbours.detector import Detections

    boxes = np.array(
        [
            [10, 10, 50, 40],  # kept
            [np.nan, 10, 50, 40],
            [1e38, 1e38, 2e38, 2e38],
            [-900, -900, -800, -800],  # far off the image
            [10, 10, 10, 40],  # empty
            [0, 0, 5000, 30],  # wider than twice the frame
            [600, 400, 660, 450],  # partly outside, centre within half a frame: kept
        ],
        np.float64,
    )
    det = Detections(boxes, np.full(7, 0.9), np.zeros(7, np.int64))
    kept, dropped = det.plausible(640, 480)
    assert dropped == 5
    assert kept.boxes.tolist() == [[10, 10, 50, 40], [600, 400, 660, 450]]
    det2 = Detections(boxes[:1], np.array([np.nan]), np.zeros(1, np.int64))
    assert det2.plausible(640, 480)[1] == 1


# -- disk full ------------------------------------------------------------------------------------
class _FullDisk:
    """A text file that takes ``room`` bytes, then raises ENOSPC (as a full disk does)."""

    def __init__(self, f, room: int):
        self.f, self.room = f, room

    def write(self, s: str) -> int:
        self.room -= len(s)
        if self.room < 0:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return self.f.write(s)

    def close(self) -> None:
        self.f.close()


def test_a_csv_on_a_full_disk_leaves_the_earlier_file_and_no_temp(at, capsys, monkeypatch):
    import uavtune.process as proc

    real = os.fdopen
    monkeypatch.setattr(proc.os, "fdopen", lambda fd, *a, **k: _FullDisk(real(fd, *a, **k), 70))
    cv2.imwrite("a.png", cv2.imread("img.png"))
    fault(
        ["run", ".", "--pipeline", "groundspeed.corners", "--altitude", "40", "--fps", "10", "--csv", "old.csv"],
        at,
        capsys,
        contains="--csv old.csv: cannot be written (No space left on device)",
    )


def test_a_recording_that_cannot_be_finished_is_removed_not_renamed(at, capsys, monkeypatch):
    """The file sink stops half-way (a full disk): the .rrd has no footer; the earlier recording stays."""
    import rerun as rr

    (at / "good.rrd").write_bytes(b"an earlier recording")
    real = rr.RecordingStream.disconnect

    def truncating(self):
        real(self)
        for tmp in at.glob(".good.rrd.*.tmp"):
            with open(tmp, "r+b") as f:
                f.truncate(max(0, tmp.stat().st_size // 2))

    monkeypatch.setattr(rr.RecordingStream, "disconnect", truncating)
    fault(RUN + ["--rrd", "good.rrd"], at, capsys, contains="the recording could not be finished")


# -- signals --------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def long_video(tmp_path_factory):
    path = tmp_path_factory.mktemp("long") / "long.mp4"
    rng = np.random.default_rng(1)
    base = cv2.GaussianBlur((rng.random((500, 700)) * 255).astype(np.uint8), (5, 5), 0)
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 30, (320, 240))
    for i in range(1500):
        w.write(cv2.cvtColor(base[i // 8 : i // 8 + 240, i // 6 : i // 6 + 320], cv2.COLOR_GRAY2BGR))
    w.release()
    return path


@pytest.mark.parametrize("sig,code", [(signal.SIGTERM, 143), (signal.SIGHUP, 129), (signal.SIGINT, 130)])
def test_a_signal_mid_run_removes_the_temps_and_keeps_the_earlier_outputs(user, long_video, sig, code):
    (user / "old.rrd").write_bytes(b"an earlier recording")
    before = snapshot(user)
    argv = [str(long_video), "--pipeline", "groundspeed.corners", "--altitude", "40"]
    proc = subprocess.Popen(
        [PY, "-m", "uavtune.cli", "run", *argv, "--csv", "old.csv", "--rrd", "old.rrd", "--quiet"],
        cwd=user,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 60
    while not list(user.glob(".old.csv.*.tmp")) and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.05)
    assert proc.poll() is None, "the run ended before the signal"
    time.sleep(0.3)
    proc.send_signal(sig)
    err = proc.stderr.read()
    proc.wait(timeout=60)
    expect_one_line(proc.returncode, err, code)
    assert snapshot(user) == before


def test_view_refuses_a_fifo_before_the_viewer_reads_it(at, capsys):
    os.mkfifo(at / "feed.rrd")
    fault(["view", "feed.rrd"], at, capsys, contains="is a FIFO")


@pytest.mark.parametrize("flags", [["--fps", "1e-300"], ["--altitude", "inf"], ["--altitude", "0"]])
def test_batch_refuses_absurd_values_once_not_per_flight(at, capsys, flags):
    argv = ["batch", "img.png", "--pipeline", "groundspeed.corners", "--out", "out"] + flags
    fault(argv if "--altitude" in flags else argv + ["--altitude", "40"], at, capsys, contains=flags[0])
    assert not (at / "out").exists()


# -- empty sources and telemetry size --------------------------------------------------------------
@pytest.mark.parametrize(
    "argv, what",
    [
        (["run", "", "--pipeline", "groundspeed.corners", "--altitude", "40"], "SOURCE ''"),
        (["run", "  ", "--pipeline", "groundspeed.corners", "--altitude", "40"], "SOURCE ' '"),
        (["serve", "", "--port", "0"], "SOURCE ''"),
        (["tune", "", "--pipeline", "groundspeed.corners", "--trials", "1"], "SOURCE ''"),
        (["batch", "", "--pipeline", "groundspeed.corners", "--altitude", "40", "--out", "out"], "INPUT ''"),
        (["batch", "img.png", "", "--pipeline", "groundspeed.corners", "--altitude", "40", "--out", "out"], "INPUT ''"),
    ],
)
def test_an_empty_source_is_refused_not_taken_as_the_default(at, capsys, argv, what):
    """An empty string is not "no source": run would open the default sample, batch the current folder."""
    line = fault(argv, at, capsys, contains=f"{what}: empty, expected")
    assert "sample:nadir" not in line
    assert not (at / "out").exists()


@pytest.mark.parametrize(
    "name, text",
    [
        ("tel.csv", "t_s,altitude_m\n" + "".join(f"{i},40\n" for i in range(2000))),
        (
            "log.srt",
            "".join(
                f"{i + 1}\n00:00:{i // 30:02d},000 --> 00:00:{i // 30:02d},033\n[rel_alt: 40.0]\n\n" for i in range(400)
            ),
        ),
    ],
)
def test_a_telemetry_or_log_over_the_size_limit_is_refused_before_reading(at, capsys, monkeypatch, name, text):
    (at / name).write_text(text)
    size = (at / name).stat().st_size
    monkeypatch.setenv("UAVTUNE_MAX_LOG_MB", str(size / 2 / 2**20))
    line = fault(RUN[:-2] + ["--telemetry", name], at, capsys, contains=f"{name}: ")
    assert "over the limit" in line and "UAVTUNE_MAX_LOG_MB" in line
    monkeypatch.setenv("UAVTUNE_MAX_LOG_MB", str(size * 2 / 2**20))  # under the limit: read (and judged on content)
    rc, err = run_cli(RUN[:-2] + ["--telemetry", name, "--quiet"], capsys)
    assert "over the limit" not in err


def test_the_log_limit_is_declared_beside_the_text_limit():
    from uavtune.io import limits

    assert limits.max_log_bytes() == limits.DEFAULT_MAX_LOG_MB * 2**20 >= limits.max_text_bytes()
