"""Soak benchmark of the browser workbench: does a server that is used for half an hour keep its
memory and its threads?

Run with ``uavtune bench soak [--minutes 30]`` or

    python -m uavtune.benchmarks.gui_soak [--minutes 30] [--recordings 20] [--window-minutes 10]

Generates two small flights (320x180, 90 frames, exact truth), starts ``uavtune serve`` on the
first and drives it from two tabs of headless chromium (Playwright, the flags of the browser
tests) until the time is up, in rounds:

- tab 1 plays the flight at "max" for a few seconds, then switches the source (the other flight,
  typed into the Path field and opened);
- tab 2 sends a slider storm (40 key presses on ``max_corners``, alternately up and down, without
  waiting for the pictures);
- ``--recordings`` times, spread evenly over the run, tab 2 clicks "Record to Rerun" and waits
  for the download.

Every 10 s the server's resident memory (``VmRSS``) and native thread count (``Threads``) are read
from ``/proc/PID/status``. Printed: the medians of the first and of the last ``--window-minutes``
(a third of the run each when it is shorter) and their ratio (target: the last within 10 % of
the first), the thread counts (target: constant), and the load average of the machine at the
start and the end (the figures are as noisy as the machine is busy).
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
from pathlib import Path

from uavtune.benchmarks.gui_latency import CHROMIUM_ARGS, _slider, _start_server, find_browser

SAMPLE_S = 10.0


def _thread_names(pid: int) -> Counter:
    """How many native threads of each name (``/proc/PID/task/*/comm``) process ``pid`` has."""
    out: Counter = Counter()
    try:
        tasks = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return out
    for t in tasks:
        try:
            out[Path(f"/proc/{pid}/task/{t}/comm").read_text().strip()] += 1
        except OSError:
            pass
    return out


def _status(pid: int) -> tuple[float, int] | None:
    """(resident memory in MB, native threads) of process ``pid``."""
    try:
        text = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return None
    rss = re.search(r"^VmRSS:\s+(\d+) kB", text, re.M)
    thr = re.search(r"^Threads:\s+(\d+)", text, re.M)
    if not (rss and thr):
        return None
    return int(rss.group(1)) / 1024.0, int(thr.group(1))


class Sampler(threading.Thread):
    """Reads the server's memory and threads every ``period`` seconds."""

    def __init__(self, pid: int, period: float = SAMPLE_S):
        super().__init__(daemon=True, name="soak-sampler")
        self.pid, self.period = pid, period
        self.samples: list[tuple[float, float, int]] = []  # (seconds since start, MB, threads)
        self.names: list[Counter] = []  # the threads by name at each sample
        self.t0 = time.monotonic()
        self._halt = threading.Event()

    def run(self) -> None:
        while not self._halt.is_set():
            s = _status(self.pid)
            if s is not None:
                self.samples.append((time.monotonic() - self.t0, *s))
                self.names.append(_thread_names(self.pid))
            self._halt.wait(self.period)

    def stop(self) -> None:
        self._halt.set()
        self.join(5)


def _flights(root: Path) -> list[Path]:
    from uavtune.synth.nadir import FlightSpec, write_flight

    out = []
    for k, (v, yaw) in enumerate(((6.0, 0.0), (9.0, 6.0))):
        spec = FlightSpec(width=320, height=180, fps=30.0, n_frames=90, speed_mps=v, yaw_rate_dps=yaw, seed=11 + k)
        write_flight(spec, root / f"flight{k}", video=True, codec="mp4v")
        out.append(root / f"flight{k}" / "flight.mp4")
    return out


def _text_input(page, label: str):
    lab = page.locator("label").filter(has_text=re.compile(rf"^{re.escape(label)}$")).first
    return lab.locator("xpath=ancestor::div[contains(@class, 'mantine-Flex-root')][1]").locator("input").first


def _choose(page, label: str, option: str) -> None:
    lab = page.locator("label").filter(has_text=re.compile(rf"^{re.escape(label)}$")).first
    page.locator(f'[id="{lab.get_attribute("for")}"]').click()
    page.get_by_role("option", name=option, exact=True).click()


def _play(page, seconds: float) -> None:
    frame = page.locator("label").filter(has_text=re.compile("^Frame$")).first
    page.locator(f'[id="{frame.get_attribute("for")}"] [role=slider]').focus()
    page.keyboard.press("Home")
    page.wait_for_timeout(300)
    page.get_by_role("button", name="Play").click()
    page.wait_for_timeout(int(seconds * 1000))
    pause = page.get_by_role("button", name="Pause")
    if pause.count():
        pause.click()


def _switch(page, path: Path) -> None:
    field = _text_input(page, "Path")
    field.fill(str(path))
    field.press("Tab")
    page.wait_for_timeout(300)  # the field's value travels to the server
    page.get_by_role("button", name="Open path").click()
    page.wait_for_function(
        "([n]) => document.body.innerText.includes(n)", arg=[path.name], timeout=30000
    )  # the Source folder names the file opened


def _storm(page, presses: int) -> None:
    slider = _slider(page, "max_corners")
    slider.focus()
    for k in range(presses):
        page.keyboard.press("ArrowRight" if k % 2 == 0 else "ArrowLeft")
        page.wait_for_timeout(15)


def _record(page, timeout_s: float) -> int:
    with page.expect_download(timeout=timeout_s * 1000) as dl:
        page.get_by_role("button", name="Record to Rerun").click()
    path = dl.value.path()
    return Path(path).stat().st_size if path else 0


def _window(samples, lo: float, hi: float, col: int) -> list[float]:
    return [s[col] for s in samples if lo <= s[0] <= hi]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--minutes", type=float, default=30.0, help="how long to drive the server (default 30)")
    ap.add_argument("--recordings", type=int, default=20, help="recordings over the run (default 20)")
    ap.add_argument(
        "--window-minutes", type=float, default=10.0, help="the first and last windows compared (default 10)"
    )
    a = ap.parse_args(argv)
    if not a.minutes > 0 or a.recordings < 0 or not a.window_minutes > 0:
        print("benchmark: --minutes and --window-minutes must be > 0, --recordings >= 0", file=sys.stderr)
        return 2
    chromium, sync_playwright = find_browser()
    if chromium is None:
        return 2

    duration = a.minutes * 60.0
    win = min(a.window_minutes * 60.0, duration / 3.0)
    root = Path(tempfile.mkdtemp(prefix="uavtune-soak-"))
    load0 = os.getloadavg()
    counts = {"rounds": 0, "presses": 0, "switches": 0, "recordings": 0, "play_s": 0.0}
    failures: list[str] = []
    proc = sampler = None
    try:
        flights = _flights(root)
        cwd = os.getcwd()
        os.chdir(root)  # the server may open what is under the folder it starts in
        try:
            proc, url, _ = _start_server(str(flights[0]), "groundspeed.corners", str(root / "home"))
        finally:
            os.chdir(cwd)
        sampler = Sampler(proc.pid)
        sampler.start()
        t0 = time.monotonic()
        rec_at = [duration * (k + 0.5) / a.recordings for k in range(a.recordings)] if a.recordings else []
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=chromium, args=CHROMIUM_ARGS)
            ctx = browser.new_context(viewport={"width": 1280, "height": 720}, accept_downloads=True)
            tabs = [ctx.new_page(), ctx.new_page()]
            for page in tabs:
                page.goto(url)
                page.wait_for_function("document.body.innerText.includes('ms per stage')", timeout=60000)
            tabs[1].get_by_text("Recording", exact=True).click()
            _choose(tabs[0], "Speed", "max")
            which = 0
            while time.monotonic() - t0 < duration:
                step = ""
                try:
                    step = "playback"
                    _play(tabs[0], 3.0)
                    counts["play_s"] += 3.0
                    step = "slider storm"
                    _storm(tabs[1], 40)
                    counts["presses"] += 40
                    step = "source switch"
                    which = 1 - which
                    _switch(tabs[0], flights[which])
                    counts["switches"] += 1
                    if rec_at and time.monotonic() - t0 >= rec_at[0]:
                        rec_at.pop(0)
                        step = "recording"
                        if _record(tabs[1], 300.0) > 0:
                            counts["recordings"] += 1
                except Exception as e:  # noqa: BLE001  (a soak goes on; the failures are counted and printed)
                    failures.append(f"{step}: {type(e).__name__}: {str(e).splitlines()[0][:160]}")
                    tabs[0].wait_for_timeout(1000)
                counts["rounds"] += 1
            browser.close()
    finally:  # the server first: nothing below may leave it running
        if proc is not None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
        if sampler is not None:
            sampler.stop()
        shutil.rmtree(root, ignore_errors=True)
    load1 = os.getloadavg()

    s = sampler.samples
    end = s[-1][0] if s else 0.0
    rss_a, rss_b = _window(s, 0.0, win, 1), _window(s, end - win, end, 1)
    thr_a, thr_b = _window(s, 0.0, win, 2), _window(s, end - win, end, 2)
    threads = [x[2] for x in s]
    print(
        f"uavtune GUI soak: {a.minutes:g} min, two tabs, {counts['rounds']} rounds ({counts['play_s']:.0f} s of "
        f"playback at max, {counts['presses']} slider presses, {counts['switches']} source switches, "
        f"{counts['recordings']} recordings); {len(s)} samples every {SAMPLE_S:g} s; {os.cpu_count()} CPUs, "
        f"load average {load0[0]:.2f} at the start, {load1[0]:.2f} at the end"
    )
    if not (rss_a and rss_b):
        print("  too few samples", file=sys.stderr)
        return 1
    ra, rb = statistics.median(rss_a), statistics.median(rss_b)
    print(
        f"  server memory (VmRSS): median {ra:.1f} MB over the first {win / 60:.1f} min, {rb:.1f} MB over the last "
        f"{win / 60:.1f} min: ratio {rb / ra:.3f} (target <= 1.10); min {min(x[1] for x in s):.1f}, "
        f"max {max(x[1] for x in s):.1f} MB"
    )
    print(
        f"  server threads (native): median {statistics.median(thr_a):.0f} first, {statistics.median(thr_b):.0f} last; "
        f"min {min(threads)}, max {max(threads)} over the run (target: constant)"
    )
    k = max(i for i, x in enumerate(s) if x[0] <= win)
    first, last = sampler.names[k], sampler.names[-1]
    diff = {n: (first[n], last[n]) for n in sorted(set(first) | set(last)) if first[n] != last[n]}
    if diff:
        print(
            "  threads by name, end of the first window -> last sample: "
            + ", ".join(f"{n} {a} -> {b}" for n, (a, b) in diff.items())
        )
    if failures:
        print(f"  {len(failures)} step(s) failed; the first: {failures[0]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
