"""Latency and playback benchmark of the browser workbench, measured in chromium.

Run with ``uavtune bench gui`` or

    python -m uavtune.benchmarks.gui_latency [--source sample:nadir] [--pipeline groundspeed.corners]
                                             [--changes 40] [--window 1280x720] [--play-seconds 5]

Starts ``uavtune serve`` in a subprocess, opens it in headless chromium (Playwright, the flags of
the browser test) and measures, in the page's own clock:

- **slider change -> new overlay painted**: a key press on the ``max_corners`` slider (alternately
  ArrowRight / ArrowLeft, so every press is a new value) until the new picture is on screen in
  the Frame panel: a new <img> arrives in the panel, its picture decodes, and the time is taken
  two animation frames later, once the frame that shows it has been produced
  (``uavtune.gui.picture.PICTURE_PROBE_JS``). The next press waits until the page is idle again
  (the readouts that follow the picture have rendered), so each figure is one change, not a queue;
- **playback frames/s displayed**: pictures shown per second in the page during playback at
  1x (the source's frame rate is the ceiling) and at "max".

Prints medians / p95 in ms and frames/s. The picture is an image element, not WebGL
(uavtune.gui.picture explains why): headless chromium without a GPU renders WebGL in software
(SwiftShader), tens of ms per frame at desktop window sizes, which only the 3D viewport
("Viewport: 3D scene") still pays.

``--tuning`` also measures the slider while the Tune folder's study runs in the tab (started from
the Tune folder, as a user would, on the same source): blocks of ``--tuning-changes`` changes, in
rounds that alternate between idle and tuning, so the two figures share the machine's load. The
study goes to a temporary user folder (``UAVTUNE_HOME``).

``--trace`` also records a Chrome performance trace of the slider changes and prints the time of
one WebGL frame in the GPU process (SwiftShader) and how many frames are drawn per change.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]

from uavtune.gui.picture import PICTURE_PROBE_JS, PICTURE_SHOWN_JS  # noqa: E402

#: the pictures painted (window.__bg, uavtune.gui.picture) and the key presses (window.__kd)
HOOKS = (
    PICTURE_PROBE_JS
    + """
document.addEventListener("keydown", () => window.__kd.push(performance.now()), true);
window.__kd = [];
"""
)


def find_browser():
    """Debian's chromium and Playwright's ``sync_playwright``, or (None, None) after a one-line
    reason on stderr."""
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        print("benchmark: chromium is not installed (apt-get install chromium)", file=sys.stderr)
        return None, None
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        print("benchmark: the playwright Python package is not installed", file=sys.stderr)
        return None, None
    return chromium, sync_playwright


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _pct(xs: list[float], q: float) -> float:
    xs = sorted(xs)
    if not xs:
        return float("nan")
    k = (len(xs) - 1) * q
    lo, hi = int(k), min(len(xs) - 1, int(k) + 1)
    return xs[lo] + (xs[hi] - xs[lo]) * (k - lo)


SERVER_LINES: list[tuple[float, str]] = []


def _drain(proc: subprocess.Popen) -> None:
    for line in proc.stdout:  # keep the pipe empty so the server never blocks
        SERVER_LINES.append((time.monotonic(), line))


def _start_server(source: str, pipeline: str | None, home: str) -> tuple[subprocess.Popen, str, float]:
    cmd = [sys.executable, "-m", "uavtune.cli", "serve", source, "--port", str(_free_port())]
    if pipeline:
        cmd += ["--pipeline", pipeline]
    t0 = time.monotonic()
    env = dict(os.environ, RERUN_ANALYTICS="0", PYTHONUNBUFFERED="1", UAVTUNE_DEBUG="1")
    env["UAVTUNE_HOME"] = home  # the Tune folder's studies: not in the user's folder
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        m = re.search(r"open (http://\S+)", line)
        if m:
            threading.Thread(target=_drain, args=(proc,), daemon=True).start()
            return proc, m.group(1), t0
    proc.kill()
    raise SystemExit("benchmark: the server printed no URL")


def _server_ms(since: float, until: float) -> list[float]:
    """Server-side time per computation (request received -> picture queued), from the
    UAVTUNE_DEBUG lines printed between two moments."""
    out = []
    for t, line in SERVER_LINES:
        m = re.search(r"since request ([\d.]+) ms", line)
        if m and since <= t <= until:
            out.append(float(m.group(1)))
    return out


def _changes(page, n: int, idle_ms: int, start: int = 0) -> list[float]:
    """``n`` key presses on the focused slider, each until its picture is painted (ms each)."""
    lat = []
    for k in range(start, start + n):
        before = page.evaluate("window.__bg.length")
        page.keyboard.press("ArrowRight" if k % 2 == 0 else "ArrowLeft")
        page.wait_for_function(f"window.__bg.length > {before}", timeout=20000)
        lat.append(
            page.evaluate(
                "(() => { const kd = window.__kd[window.__kd.length - 1]; "
                "return window.__bg.find(t => t > kd) - kd; })()"
            )
        )
        page.wait_for_timeout(idle_ms)
    return lat


def _tuning_blocks(page, slider, rounds: int, n: int, idle_ms: int) -> dict[str, list[float]]:
    """Slider latency idle and while a study runs (see the module docstring), in alternating rounds."""
    out: dict[str, list[float]] = {"idle": [], "tuning": []}
    page.get_by_text("Tune", exact=True).first.click()
    page.get_by_role("button", name="Start tuning").wait_for(timeout=30000)
    trials = page.get_by_label("Trials")
    trials.fill("2000")
    trials.press("Enter")
    k = 0
    for r in range(rounds):
        for mode in ("tuning", "idle") if r % 2 == 0 else ("idle", "tuning"):
            if mode == "tuning":
                page.get_by_role("button", name="Start tuning").click()
                # the worker is in its trials (not starting up) once the first one is stored
                page.wait_for_function("/running: [1-9]/.test(document.body.innerText)", timeout=180000, polling=500)
            slider.focus()
            page.wait_for_timeout(idle_ms)
            out[mode] += _changes(page, n, idle_ms, k)
            k += n
            if mode == "tuning":
                page.get_by_role("button", name="Stop").click()
                page.wait_for_function("/done: /.test(document.body.innerText)", timeout=30000, polling=500)
                page.wait_for_timeout(1000)
    return out


def _slider(page, label: str):
    lab = page.locator("label").filter(has_text=re.compile(rf"^{re.escape(label)}")).first
    return page.locator(f'[id="{lab.get_attribute("for")}"] [role=slider]')


def _count_during(page, seconds: float) -> tuple[float, float]:
    """(pictures shown per second, pictures arrived per second) over ``seconds`` of playback, or
    until the playback reaches the end of the source (at "max" a 5-s sample lasts about 2 s)."""
    n0, s0 = page.evaluate("[window.__bg.length, window.__src]")
    t0 = time.monotonic()
    while time.monotonic() - t0 < seconds:
        page.wait_for_timeout(100)
        if page.get_by_role("button", name="Play").count():  # ended: the button says Play again
            break
    n1, s1 = page.evaluate("[window.__bg.length, window.__src]")
    dt = time.monotonic() - t0
    return (n1 - n0) / dt, (s1 - s0) / dt


def _play(page, speed: str, seconds: float) -> tuple[float, float]:
    lab = page.locator("label").filter(has_text=re.compile("^Speed$")).first
    page.locator(f'[id="{lab.get_attribute("for")}"]').click()
    page.get_by_role("option", name=speed, exact=True).click()
    frame = page.locator("label").filter(has_text=re.compile("^Frame$")).first
    page.locator(f'[id="{frame.get_attribute("for")}"] [role=slider]').focus()
    page.keyboard.press("Home")  # back to frame 0
    page.wait_for_timeout(600)
    page.get_by_role("button", name="Play").click()
    page.wait_for_timeout(500)
    fps = _count_during(page, seconds)
    pause = page.get_by_role("button", name="Pause")
    if pause.count():
        pause.click()
    page.wait_for_timeout(300)
    return fps


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--source", default="sample:nadir")
    ap.add_argument("--pipeline", default="groundspeed.corners")
    ap.add_argument("--param", default="max_corners", help="the slider to move")
    ap.add_argument("--changes", type=int, default=40)
    ap.add_argument("--window", default="1280x720", help="browser window WxH")
    ap.add_argument("--play-seconds", type=float, default=3.0, help="measured playback (inside the source)")
    ap.add_argument("--idle-ms", type=int, default=700, help="pause between two changes")
    ap.add_argument("--tuning", action="store_true", help="also measure the slider while a study runs in the tab")
    ap.add_argument("--tuning-rounds", type=int, default=2, help="rounds of (tuning, idle) blocks")
    ap.add_argument("--tuning-changes", type=int, default=20, help="slider changes per block")
    ap.add_argument(
        "--trace",
        metavar="OUT.json",
        help="record a Chrome trace of the slider changes and print the software-WebGL frame time",
    )
    a = ap.parse_args(argv)
    chromium, sync_playwright = find_browser()
    if chromium is None:
        return 2
    w, h = (int(v) for v in a.window.lower().split("x"))

    proc = None
    home = tempfile.mkdtemp(prefix="uavtune-gui-bench-")
    try:
        with sync_playwright() as p:
            # the browser is already open when the server starts, as for a user
            browser = p.chromium.launch(executable_path=chromium, args=CHROMIUM_ARGS)
            page = browser.new_page(viewport={"width": w, "height": h})
            page.add_init_script(HOOKS)
            proc, url, t_launch = _start_server(a.source, a.pipeline, home)
            t_nav = time.monotonic()
            page.goto(url)
            # the first picture on screen: arrived, decoded and in the panel once it is fitted
            page.wait_for_function(f"{PICTURE_SHOWN_JS} !== null", timeout=30000)
            t_first = time.monotonic()
            page.wait_for_function("document.body.innerText.includes('ms per stage')", timeout=30000)
            bw, bh, nw, nh = page.evaluate(PICTURE_SHOWN_JS)
            k = min(bw / nw, bh / nh)  # CSS object-fit: contain
            size = (round(nw * k), round(nh * k), nw, nh)

            # slider change -> new overlay painted
            slider = _slider(page, a.param)
            slider.focus()
            page.wait_for_timeout(a.idle_ms)
            if a.trace:
                browser.start_tracing(page=page, path=a.trace, categories=["devtools.timeline", "gpu"])
            t_lat0 = time.monotonic()
            lat = _changes(page, a.changes, a.idle_ms)
            srv = _server_ms(t_lat0, time.monotonic())
            if a.trace:
                browser.stop_tracing()
            load0 = os.getloadavg()
            blocks = _tuning_blocks(page, slider, a.tuning_rounds, a.tuning_changes, a.idle_ms) if a.tuning else None
            load1 = os.getloadavg()

            # playback (the sample is 150 frames = 5 s at 30 fps: measure inside it)
            fps_1x = _play(page, "1x", a.play_seconds)
            fps_max = _play(page, "max", a.play_seconds)
            browser.close()
    finally:
        if proc is not None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
        shutil.rmtree(home, ignore_errors=True)

    print(
        f"uavtune GUI benchmark: {a.source}, {a.pipeline}, chromium {a.window} "
        f"(picture {size[2]}x{size[3]} shown at {size[0]}x{size[1]} in the Frame panel), {os.cpu_count()} CPUs"
    )
    print(
        f"  start-up: server launch -> first overlaid frame painted {t_first - t_launch:.2f} s "
        f"(URL printed after {t_nav - t_launch:.2f} s; page load -> first frame {t_first - t_nav:.2f} s)"
    )
    print(
        f"  slider change -> new overlay painted ({len(lat)} changes): median {statistics.median(lat):.0f} ms, "
        f"p95 {_pct(lat, 0.95):.0f} ms, min {min(lat):.0f} ms, max {max(lat):.0f} ms"
    )
    if srv:
        print(
            f"    of which server (request received -> picture queued): median {statistics.median(srv):.0f} ms, "
            f"p95 {_pct(srv, 0.95):.0f} ms; the rest is transport, the browser's JPEG decode and paint"
        )
    if blocks:
        idle, tun = blocks["idle"], blocks["tuning"]
        loads = [" ".join(f"{x:.2f}" for x in la) for la in (load0, load1)]
        print(
            f"  while tuning ({a.tuning_rounds} rounds of {a.tuning_changes} changes idle and tuning, alternating; "
            f"load average {loads[0]} before, {loads[1]} after):"
        )
        for name, xs in (("idle", idle), ("tuning", tun)):
            print(f"    {name:7s} median {statistics.median(xs):.0f} ms, p95 {_pct(xs, 0.95):.0f} ms")
        print(
            f"    tuning / idle: x{statistics.median(tun) / statistics.median(idle):.2f} the median, "
            f"x{_pct(tun, 0.95) / _pct(idle, 0.95):.2f} the p95"
        )
    print(
        f"  playback displayed: {fps_1x[0]:.1f} frames/s at 1x (source 30 fps; {fps_1x[1]:.1f}/s arrived), "
        f"{fps_max[0]:.1f} frames/s at max ({fps_max[1]:.1f}/s arrived)"
    )
    if a.trace:
        gl, n_changes = _webgl_frames(a.trace)
        if gl:
            print(
                f"  browser (Chrome trace {a.trace}): one WebGL frame in the GPU process (SwiftShader) median "
                f"{statistics.median(gl):.1f} ms, p95 {_pct(gl, 0.95):.1f} ms; {len(gl) / max(1, n_changes):.1f} "
                f"frames drawn per change"
            )
    return 0


def _webgl_frames(path: str) -> tuple[list[float], int]:
    """Durations (ms) of the GPU process's WebGL tasks (one per drawn frame) and the number of
    key presses in a Chrome trace."""
    import json

    ev = json.loads(Path(path).read_text())
    ev = ev["traceEvents"] if isinstance(ev, dict) else ev
    gl = [e["dur"] / 1000 for e in ev if e.get("ph") == "X" and e.get("name") == "WebGL" and e.get("dur")]
    keys = sum(
        1 for e in ev if e.get("name") == "EventDispatch" and e.get("args", {}).get("data", {}).get("type") == "keydown"
    )
    return gl, keys


if __name__ == "__main__":
    sys.exit(main())
