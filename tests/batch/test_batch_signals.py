"""A signal to ``uavtune batch --jobs 2`` while its workers write: the parent exits 128 + N with one
line, the workers stop too, and no temporary file is left beside the outputs."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from tests.faults.test_faults import expect_one_line


@pytest.fixture(scope="module")
def long_flights(tmp_path_factory):
    """Three videos of 600 frames each (a worker needs seconds for one)."""
    root = tmp_path_factory.mktemp("longflights")
    rng = np.random.default_rng(2)
    base = cv2.GaussianBlur((rng.random((500, 700)) * 255).astype(np.uint8), (5, 5), 0)
    for k in range(3):
        w = cv2.VideoWriter(str(root / f"f{k}.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), 30, (320, 240))
        for i in range(600):
            y, x = (i + 7 * k) // 8, (i + 5 * k) // 6
            w.write(cv2.cvtColor(base[y : y + 240, x : x + 320], cv2.COLOR_GRAY2BGR))
        w.release()
    return root


def _children(pid: int) -> set[int]:
    out = set()
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            out |= {int(c) for c in (task / "children").read_text().split()}
        except OSError:
            pass
    return out


def _alive(pid: int) -> bool:
    try:
        st = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return st.rsplit(")", 1)[1].split()[0] != "Z"


def _temps(folder: Path) -> list[Path]:
    return [p for p in folder.rglob(".*") if p.is_file() and p.name.endswith(".tmp")]


@pytest.mark.parametrize(
    "sig, group",
    [
        (signal.SIGTERM, False),
        (signal.SIGHUP, False),
        (signal.SIGINT, False),
        (signal.SIGHUP, True),
        (signal.SIGINT, True),
    ],
    ids=["TERM-parent", "HUP-parent", "INT-parent", "HUP-group", "INT-group"],
)
def test_a_signal_stops_the_workers_soon_and_leaves_no_temps(long_flights, tmp_path, sig, group):
    """``kill`` signals the parent only; a terminal's Ctrl-C or hang-up the whole process group."""
    out = tmp_path / "out"
    argv = ["batch", str(long_flights), "--pipeline", "groundspeed.corners", "--altitude", "40"]
    proc = subprocess.Popen(
        [sys.executable, "-m", "uavtune.cli", *argv, "--out", str(out), "--jobs", "2", "--rrd", "--quiet"],
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    deadline = time.monotonic() + 120
    # both workers are writing: two flights have a temporary CSV beside their outputs
    while time.monotonic() < deadline and proc.poll() is None:
        if out.is_dir() and len({p.parent for p in _temps(out) if ".result.csv." in p.name}) >= 2:
            break
        time.sleep(0.05)
    assert proc.poll() is None, "the batch ended before the signal"
    workers = _children(proc.pid)
    assert len(workers) >= 2
    time.sleep(0.3)
    t0 = time.monotonic()
    if group:
        os.killpg(proc.pid, sig)
    else:
        proc.send_signal(sig)
    err = proc.stderr.read()
    proc.wait(timeout=60)
    took = time.monotonic() - t0
    assert took < 30, f"the batch took {took:.0f} s to stop"
    expect_one_line(proc.returncode, err, 128 + sig, contains="uavtune: ")
    deadline = time.monotonic() + 10
    while any(_alive(w) for w in workers) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not any(_alive(w) for w in workers), "a worker outlived the batch"
    assert _temps(out) == []
    for flight in out.iterdir():  # a flight either finished (its outputs whole) or left no output
        if flight.is_dir():
            names = {p.name for p in flight.iterdir()}
            assert names in (set(), {"result.csv", "result.rrd", "flight.json"}), names
