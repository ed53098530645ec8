"""Recordings of unusual flights: a video whose container gives no usable frame rate, recording
options given without a recording, and the documented entity layout. Inputs are generated in
``tmp_path``; recordings are read back with rerun.chunk.RrdReader."""

from __future__ import annotations

import re
import struct
from pathlib import Path

import cv2
import numpy as np
import pyarrow as pa
import pytest

rr = pytest.importorskip("rerun")
from rerun.chunk import RrdReader  # noqa: E402

from uavtune.cli import main  # noqa: E402

W, H = 96, 64
DOCS = Path(__file__).resolve().parents[2] / "docs" / "recording.md"


@pytest.fixture(autouse=True)
def _no_analytics(monkeypatch):
    monkeypatch.setenv("CI", "1")


def _mjpg(path: Path, n: int, fps: float = 25.0) -> Path:
    rng = np.random.default_rng(0)
    ground = rng.integers(0, 256, (H + 40, W + 40, 3), dtype=np.uint8)
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (W, H))
    for i in range(n):
        w.write(np.ascontiguousarray(ground[i : i + H, 2 * i : 2 * i + W]))
    w.release()
    return path


def _with_rate(path: Path, rate: int, scale: int = 1) -> Path:
    """The AVI with the video stream's rate / scale (frames per second) set in its stream header."""
    data = bytearray(path.read_bytes())
    i = data.find(b"strh")
    off = i + 28  # fourcc, size, fccType, fccHandler, flags, priority + language, initial frames
    data[off : off + 8] = struct.pack("<II", scale, rate)
    path.write_bytes(bytes(data))
    return path


def _times(rrd: Path, entity: str) -> list[tuple[int, int]]:
    """(frame, time in ns) of every row of ``entity``, in frame order."""
    out = []
    for ch in RrdReader(str(rrd)).stream():
        if ch.entity_path.lstrip("/") != entity or ch.is_static:
            continue
        rb = ch.to_record_batch()
        frames = rb.column("frame").to_pylist()
        times = rb.column("time").cast(pa.int64()).to_pylist()
        out += zip(frames, times)
    return sorted(out)


def _entities(rrd: Path) -> set[str]:
    return {ch.entity_path.lstrip("/") for ch in RrdReader(str(rrd)).stream()}


def _run(*args: str) -> int:
    return main(["run", *args, "--quiet"])


def test_a_video_without_a_usable_frame_rate_or_time_stamps_asks_for_fps(tmp_path, capsys):
    # a container rate of 1e9 fps: out of range, and every frame's time stamp rounds to 0 ms
    video = _with_rate(_mjpg(tmp_path / "v.avi", 6), 1_000_000_000)
    out = tmp_path / "out.rrd"
    args = (str(video), "--pipeline", "groundspeed.corners", "--altitude", "40", "--rrd", str(out))
    rc = _run(*args)
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and "--fps" in err, err
    assert not out.exists() and list(tmp_path.iterdir()) == [video]
    assert _run(*args, "--fps", "25") == 0
    times = _times(out, "camera/image")
    assert [f for f, _ in times] == list(range(6))
    assert [t for _, t in times] == [round(f * 1e9 / 25) for f in range(6)]


def test_a_video_with_time_stamps_but_no_frame_rate_is_timed_by_them(tmp_path):
    # 100000 fps is out of range as a frame rate, but each frame still has its own time stamp
    video = _with_rate(_mjpg(tmp_path / "v.avi", 4), 100_000)
    out = tmp_path / "out.rrd"
    assert _run(str(video), "--pipeline", "groundspeed.corners", "--altitude", "40", "--rrd", str(out)) == 0
    times = [t for _, t in _times(out, "camera/image")]
    assert len(times) == 4 and all(b > a for a, b in zip(times, times[1:]))


@pytest.mark.parametrize(
    "option",
    [
        ("--rrd-video", "reference"),
        ("--rrd-jpeg-quality", "0"),
        ("--rrd-jpeg-quality", "50"),
        ("--rrd-image-every", "3"),
    ],
)
def test_a_recording_option_without_rrd_is_refused_not_ignored(tmp_path, capsys, option):
    video = _mjpg(tmp_path / "v.avi", 3)
    rc = _run(str(video), "--pipeline", "groundspeed.corners", "--altitude", "40", *option)
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and option[0] in err and "only with --rrd" in err, err


@pytest.mark.parametrize(
    "option", [("--rrd-jpeg-quality", "0"), ("--rrd-jpeg-quality", "101"), ("--rrd-image-every", "0")]
)
def test_a_recording_option_out_of_range_is_named_as_given_before_processing(tmp_path, capsys, monkeypatch, option):
    from uavtune import session

    opened = []
    monkeypatch.setattr(session, "build_session", lambda *a, **k: opened.append(a) or pytest.fail("opened"))
    video = _mjpg(tmp_path / "v.avi", 3)
    out = tmp_path / "out.rrd"
    rc = _run(str(video), "--pipeline", "groundspeed.corners", "--altitude", "40", "--rrd", str(out), *option)
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and err.startswith(f"uavtune: error: {option[0]} {option[1]}:"), err
    assert opened == [] and not out.exists()


def _documented() -> tuple[set[str], set[str]]:
    """The entity paths of docs/recording.md's table, and the names its ``metrics/*`` row lists."""
    rows = [ln for ln in DOCS.read_text().splitlines() if ln.startswith("| `")]
    paths = {ln.split("`")[1] for ln in rows}
    metrics_row = next(ln for ln in rows if ln.startswith("| `metrics/*`"))
    return paths, set(re.findall(r"`([a-z_]+)`", metrics_row))


@pytest.mark.parametrize("pipeline", ["groundspeed.corners", "groundspeed.edges", "runway", "neighbours"])
def test_every_recorded_entity_is_in_the_documented_layout(tmp_path, pipeline):
    video = _mjpg(tmp_path / "v.avi", 4)
    out = tmp_path / "out.rrd"
    assert _run(str(video), "--pipeline", pipeline, "--altitude", "40", "--rrd", str(out)) == 0
    paths, metrics = _documented()
    for entity in _entities(out) - {"__properties"}:
        if entity.startswith("metrics/truth/"):
            continue
        if entity.startswith("metrics/"):
            assert entity.removeprefix("metrics/") in metrics, entity
        else:
            assert entity in paths, entity


def _zero_frames(path: Path, frames: tuple[int, ...]) -> Path:
    """The MJPG AVI with the JPEG data of ``frames`` overwritten with zeros (corrupt frames)."""
    data = bytearray(path.read_bytes())
    starts = [m.start() for m in re.finditer(b"\xff\xd8\xff", bytes(data))]
    for k in frames:
        a, b = starts[k], starts[k + 1] - 8  # up to the next frame's chunk header
        data[a:b] = bytes(b - a)
    path.write_bytes(bytes(data))
    return path


def test_corrupt_frames_in_the_middle_are_absent_and_the_others_keep_their_index_and_time(tmp_path):
    video = _zero_frames(_mjpg(tmp_path / "v.avi", 8), (3, 4))
    out = tmp_path / "out.rrd"
    assert _run(str(video), "--pipeline", "groundspeed.corners", "--altitude", "40", "--rrd", str(out)) == 0
    expected = [(f, round(f * 1e9 / 25)) for f in (0, 1, 2, 5, 6, 7)]
    for entity in ("camera/image", "world/camera", "metrics/n_points"):
        assert _times(out, entity) == expected, entity
