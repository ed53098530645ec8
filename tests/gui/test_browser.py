"""The workbench in a real browser: `uavtune serve sample:nadir` in a subprocess, Debian's chromium
driven by Playwright.

Checks: the first overlaid frame arrives; a parameter slider moved with the keyboard changes the
overlay pixels and the readouts; a preset saved into presets/ and the one downloaded by the
browser both load and validate with the new value; a second tab has its own state; switching the
pipeline regenerates the controls and repaints. Skipped with the reason when chromium, Playwright
or the bundled sample is missing.

Set UAVTUNE_SHOTS=DIR to keep the screenshots.
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from tests.helpers import ROOT  # noqa: E402

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]

try:
    from playwright.sync_api import sync_playwright
except ImportError:  # pragma: no cover - depends on the machine
    sync_playwright = None

pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed (apt-get install chromium)"),
    pytest.mark.skipif(sync_playwright is None, reason="the playwright Python package is not installed"),
    pytest.mark.skipif(
        not (ROOT / "samples" / "nadir" / "sample.json").is_file(),
        reason="the bundled sample is missing (uavtune samples --regenerate)",
    ),
]

from uavtune.gui.picture import PICTURE_PROBE_JS as HOOKS  # noqa: E402  (counts the pictures painted: window.__bg)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    """The server, with its own user folder (``proc.home``: presets, studies), never the user's;
    what it printed is kept in ``proc.lines`` for a failing test to show."""
    home = tmp_path_factory.mktemp("home")
    env = dict(os.environ, RERUN_ANALYTICS="0", PYTHONUNBUFFERED="1", UAVTUNE_HOME=str(home))
    t0 = time.monotonic()
    proc = subprocess.Popen(
        [sys.executable, "-m", "uavtune.cli", "serve", "sample:nadir", "--port", str(free_port())],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    url = None
    lines = []
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        lines.append(line)
        m = re.search(r"open (http://\S+)", line)
        if m:
            url = m.group(1)
            break
    if url is None:
        proc.kill()
        pytest.fail("the server printed no URL:\n" + "".join(lines))
    # keep reading: a full pipe would block the server (and shows its output on a failure)
    threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True).start()
    proc.home, proc.lines = home, lines
    yield url, t0, proc
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()


def by_label(page, label: str):
    """The control a viser label points at (its ``for`` attribute)."""
    lab = page.locator("label").filter(has_text=re.compile(rf"^{re.escape(label)}")).first
    return page.locator(f'[id="{lab.get_attribute("for")}"]')


def text_input(page, label: str):
    """The text field in the row of a viser label (Mantine gives text inputs their own ids)."""
    lab = page.locator("label").filter(has_text=re.compile(rf"^{re.escape(label)}$")).first
    return lab.locator("xpath=ancestor::div[contains(@class, 'mantine-Flex-root')][1]").locator("input").first


def choose(page, label: str, option: str) -> None:
    by_label(page, label).click()
    page.get_by_role("option", name=option, exact=True).click()


def viewport_png(page, path: Path) -> np.ndarray:
    """A screenshot of the picture in the Frame panel (the largest image on the page) as an array."""
    import cv2

    # each picture is a new <img> that replaces the last: an element found a moment before may be
    # detached when asked for its box (None), or none may be in the page between the two: retry
    for _ in range(50):
        boxes = []
        for c in page.locator("img").all():
            try:
                b = c.bounding_box(timeout=1000)
            except Exception:  # noqa: BLE001  (detached while asked)
                b = None
            if b and b["width"] > 0 and b["height"] > 0:
                boxes.append(b)
        if boxes:
            break
        page.wait_for_timeout(100)
    assert boxes, "no picture in the page"
    box = max(boxes, key=lambda b: b["width"] * b["height"])
    page.screenshot(path=str(path), clip=box)
    return cv2.imread(str(path))


def readouts(page) -> str:
    return page.locator("table").filter(has_text="speed (m/s)").first.inner_text()


def n_pictures(page) -> int:
    return page.evaluate("window.__bg.length")


def test_workbench_in_chromium(server, tmp_path):
    from uavtune.io.presets import load_preset

    url, t_start, proc = server
    shots = Path(os.environ.get("UAVTUNE_SHOTS") or tmp_path)
    shots.mkdir(parents=True, exist_ok=True)
    preset_name = f"browser-test-{os.getpid()}"
    saved = proc.home / "presets" / f"{preset_name}.json"
    t_test = time.monotonic()
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            ctx = browser.new_context(viewport={"width": 1400, "height": 850}, accept_downloads=True)
            ctx.add_init_script(HOOKS)
            page = ctx.new_page()
            page.goto(url)
            # 1. the first overlaid frame
            page.wait_for_function("window.__bg.length >= 1", timeout=20000)
            first_frame_s = time.monotonic() - t_start
            page.wait_for_function("document.body.innerText.includes('ms per stage')", timeout=15000)
            before_txt = readouts(page)
            before = viewport_png(page, shots / "1-first-frame.png")
            assert before is not None and before.std() > 10  # a picture, not a blank panel
            assert before.shape[1] > 600  # large, not a control-panel thumbnail
            assert "groundspeed.corners" in page.inner_text("body")

            # 2. move a parameter slider with the keyboard
            slider = by_label(page, "max_corners").locator("[role=slider]")
            start = int(slider.get_attribute("aria-valuenow"))
            n0 = n_pictures(page)
            slider.focus()
            for _ in range(5):
                page.keyboard.press("ArrowRight")
            page.wait_for_function(f"window.__bg.length > {n0}", timeout=10000)
            page.wait_for_function(
                "([old]) => { const t = [...document.querySelectorAll('table')].find(t => "
                "t.innerText.includes('speed (m/s)')); return t && t.innerText !== old; }",
                arg=[before_txt],
                timeout=10000,
            )
            assert int(slider.get_attribute("aria-valuenow")) == start + 50
            after_txt = readouts(page)
            after = viewport_png(page, shots / "2-after-slider.png")
            assert after.shape == before.shape
            changed = (np.abs(after.astype(int) - before.astype(int)).max(axis=2) > 40).mean()
            assert changed > 0.001, f"overlay pixels did not change ({changed:.5f})"
            assert after_txt != before_txt
            points = lambda txt: int(re.search(r"points\s+(\d+)", txt).group(1))
            assert points(after_txt) != points(before_txt)  # more corners asked, more tracked

            # 3. a second tab has its own state
            page2 = ctx.new_page()
            page2.goto(url)
            page2.wait_for_function("window.__bg.length >= 1", timeout=20000)
            s2 = by_label(page2, "max_corners").locator("[role=slider]")
            assert int(s2.get_attribute("aria-valuenow")) == start
            page2.close()

            # 4. save a preset into presets/ and download one
            page.get_by_text("Presets", exact=True).click()
            name_field = text_input(page, "Name")
            name_field.fill(preset_name)
            name_field.press("Tab")
            page.wait_for_timeout(300)  # the text field's value travels to the server
            page.get_by_role("button", name="Save preset").click()
            page.wait_for_function(f"document.body.innerText.includes('presets/{preset_name}.json')", timeout=10000)
            pr = load_preset(saved)
            assert pr.pipeline == "groundspeed.corners" and pr.params["max_corners"] == start + 50
            with page.expect_download(timeout=10000) as dl:
                page.get_by_role("button", name="Download preset").click()
            download = dl.value
            assert download.suggested_filename == f"{preset_name}.json"
            got = tmp_path / download.suggested_filename
            download.save_as(got)
            pr = load_preset(got)
            assert pr.pipeline == "groundspeed.corners" and pr.params["max_corners"] == start + 50

            # 4b. record the flight to Rerun from the GUI; the download carries the parameters used
            from uavtune.record.documents import read_preset

            page.get_by_text("Recording", exact=True).click()
            with page.expect_download(timeout=90000) as dl:
                page.get_by_role("button", name="Record to Rerun").click()
            rrd = tmp_path / dl.value.suggested_filename
            dl.value.save_as(rrd)
            assert rrd.suffix == ".rrd" and rrd.stat().st_size > 100_000
            pr = read_preset(rrd)
            assert pr.pipeline == "groundspeed.corners" and pr.params["max_corners"] == start + 50

            # 5. switch the pipeline
            n0 = n_pictures(page)
            choose(page, "Pipeline", "groundspeed.edges")
            page.wait_for_function(f"window.__bg.length > {n0}", timeout=15000)
            page.wait_for_function("document.body.innerText.includes('canny_low')", timeout=10000)
            page.wait_for_function(
                "document.body.innerText.includes('canny') && document.body.innerText.includes('ms per stage')",
                timeout=10000,
            )
            assert page.locator("label").filter(has_text=re.compile("^max_corners")).count() == 0
            viewport_png(page, shots / "3-edges.png")
            page.screenshot(path=str(shots / "4-page.png"))
        finally:
            browser.close()
            if saved.exists():
                saved.unlink()
    assert proc.poll() is None, "the server died"
    assert first_frame_s < 20
    assert time.monotonic() - t_test < 120
