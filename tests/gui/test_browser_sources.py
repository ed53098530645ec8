"""A user's own sources in a real browser, in one chromium session: `uavtune serve FOLDER` on a
read-only image folder that names no frame rate (it opens at the default, the GUI asks for the
frame rate, the folder stays untouched, and it plays); the picture's box fills the Frame panel
at several window sizes, with dark bars; picking a sample in the Source folder switches to its
pipeline (the runway outline appears on sample:approach, tracked UAVs on sample:formation); A
and B are side by side (or one above the other when asked); the folder opened again from the
Path field asks for its frame rate again. Skipped with the reason when
chromium, Playwright or the bundled samples are missing.

Set UAVTUNE_SHOTS=DIR to keep the screenshots.
"""

from __future__ import annotations

import os
import re
import signal
import stat
import subprocess
import sys
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from tests.gui.test_browser import (
    CHROMIUM,
    CHROMIUM_ARGS,
    by_label,
    choose,
    free_port,
    sync_playwright,
    text_input,
    viewport_png,
)
from tests.helpers import ROOT
from uavtune.gui.picture import PICTURE_PROBE_JS as HOOKS

pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed (apt-get install chromium)"),
    pytest.mark.skipif(sync_playwright is None, reason="the playwright Python package is not installed"),
    pytest.mark.skipif(
        not (ROOT / "samples" / "approach" / "sample.json").is_file(),
        reason="the bundled samples are missing (uavtune samples --regenerate)",
    ),
]

N_IMAGES = 8


@pytest.fixture(scope="module")
def photos(tmp_path_factory):
    """Eight frames of the nadir sample as PNGs in a read-only folder without fps.txt / source.json."""
    folder = tmp_path_factory.mktemp("own") / "photos"
    folder.mkdir()
    cap = cv2.VideoCapture(str(ROOT / "samples" / "nadir" / "flight.mp4"))
    for i in range(N_IMAGES):
        ok, img = cap.read()
        assert ok
        cv2.imwrite(str(folder / f"frame{i}.png"), img)
    cap.release()
    folder.chmod(stat.S_IRUSR | stat.S_IXUSR)
    yield folder
    folder.chmod(stat.S_IRWXU)


@pytest.fixture(scope="module")
def server(photos):
    env = dict(os.environ, RERUN_ANALYTICS="0", PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "uavtune.cli",
            "serve",
            str(photos),
            "--port",
            str(free_port()),
            "--allow",
            str(photos.parent),
        ],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    url, lines = None, []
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
    threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True).start()
    yield url
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()


def body(page) -> str:
    return page.inner_text("body")


def picture_box(page) -> dict:
    """The picture's box, the Frame panel's box around it, its background and its natural size."""
    return page.evaluate(
        """() => {
        const im = [...document.images].filter(i => i.naturalWidth > 64 && i.alt === "frame").pop();
        const r = im.getBoundingClientRect();
        const p = im.closest(".mantine-ScrollArea-viewport").getBoundingClientRect();
        return {img: [r.left, r.top, r.width, r.height], panel: [p.left, p.top, p.width, p.height],
                bg: getComputedStyle(im).backgroundColor, natural: [im.naturalWidth, im.naturalHeight],
                window: [window.innerWidth, window.innerHeight]};
    }"""
    )


def wait_picture(page, n0: int) -> None:
    page.wait_for_function(f"window.__bg.length > {n0}", timeout=20000)


def test_own_folder_samples_and_compare_in_chromium(server, photos, tmp_path):
    shots = Path(os.environ.get("UAVTUNE_SHOTS") or tmp_path)
    shots.mkdir(parents=True, exist_ok=True)
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            ctx = browser.new_context(viewport={"width": 1400, "height": 900})
            ctx.add_init_script(HOOKS)
            page = ctx.new_page()
            page.goto(server)

            # 1. the folder opens at the default frame rate and says so; no command-line advice
            page.wait_for_function("window.__bg.length >= 1", timeout=30000)
            page.wait_for_function("document.body.innerText.includes('frame rate assumed 1 fps')", timeout=15000)
            text = body(page)
            assert "folder, 960×540, 8 frame(s) @ 1 fps" in text
            assert "speeds in m/s assume 40 m above ground" in text
            assert "pass --" not in text and "--fps" not in text and "--camera" not in text
            fps = by_label(page, "Frame rate (fps)")
            assert fps.is_enabled() and float(fps.input_value()) == 1.0
            viewport_png(page, shots / "1-folder.png")

            # 2. the picture's box fills the Frame panel, dark bars where the shapes differ
            for w, h in ((1280, 720), (1920, 1080), (900, 700), (1400, 900)):
                page.set_viewport_size({"width": w, "height": h})
                page.wait_for_timeout(300)
                box = picture_box(page)
                (_, y, iw, ih), (_, py, pw, ph) = box["img"], box["panel"]
                assert iw >= pw - 4 and y + ih >= py + ph - 16, (w, h, box)
                assert y + ih <= h + 1, (w, h, box)  # not below the window
                assert box["bg"] == "rgb(30, 30, 30)"
            page.screenshot(path=str(shots / "2-window.png"))

            # 3. set the frame rate: the note goes, it plays
            n0 = page.evaluate("window.__bg.length")
            fps.fill("5")
            fps.press("Tab")
            page.wait_for_function("document.body.innerText.includes('8 frame(s) @ 5 fps')", timeout=15000)
            assert "frame rate assumed" not in body(page)
            page.get_by_role("button", name="Play").click()
            page.wait_for_function(
                "/frame 7 \\/ 7/.test(document.body.innerText)", timeout=30000
            )  # played to the last image
            assert page.evaluate("window.__bg.length") >= n0 + 3
            assert sorted(os.listdir(photos)) == [f"frame{i}.png" for i in range(N_IMAGES)]  # nothing written

            # 4. a sample brings its pipeline: the runway outline (magenta) on the approach
            magenta = lambda img: int(
                (
                    (np.abs(img[..., 0].astype(int) - 220) < 40)
                    & (img[..., 1] < 110)
                    & (np.abs(img[..., 2].astype(int) - 220) < 40)
                ).sum()
            )
            before = magenta(viewport_png(page, shots / "3-before-sample.png"))
            n0 = page.evaluate("window.__bg.length")
            choose(page, "Sample", "sample:approach")
            page.wait_for_function("document.body.innerText.includes('runway uses no altitude')", timeout=30000)
            wait_picture(page, n0)
            page.wait_for_function("document.body.innerText.includes('inliers')", timeout=15000)
            assert by_label(page, "Pipeline").input_value() == "runway"
            page.wait_for_timeout(500)
            after = magenta(viewport_png(page, shots / "4-approach.png"))
            assert after > before + 200, (before, after)

            # 5. ... and the neighbours pipeline with its tracked UAVs on the formation
            choose(page, "Sample", "sample:formation")
            page.wait_for_function("/tracks \\(seen \\/ kept\\)\\s+[1-9]/.test(document.body.innerText)", timeout=40000)
            assert by_label(page, "Pipeline").input_value() == "neighbours"
            table = page.locator("table").filter(has_text="detections (weak)").first.inner_text()
            strong = int(re.search(r"detections \(weak\)\s+(\d+)", table).group(1))
            assert strong >= 1
            viewport_png(page, shots / "5-formation.png")

            # 6. A/B: side by side is A beside B; B follows A, said beside the copy button
            page.get_by_text("Compare A/B", exact=True).first.click()  # the folder opens
            page.wait_for_timeout(300)
            n0 = page.evaluate("window.__bg.length")
            page.locator("label", has_text=re.compile(r"^Compare A/B$")).last.click()
            wait_picture(page, n0)
            page.wait_for_function(
                "[...document.images].some(i => i.alt === 'frame' && i.naturalWidth === 2 * 640 + 6)", timeout=15000
            )
            assert picture_box(page)["natural"] == [2 * 640 + 6, 480]
            assert by_label(page, "B").input_value() == "follows A"
            page.wait_for_function("document.body.innerText.includes('B is the same as A')", timeout=10000)
            viewport_png(page, shots / "6-side-by-side.png")
            choose(page, "Layout", "one above the other")
            page.wait_for_function(
                "[...document.images].some(i => i.alt === 'frame' && i.naturalHeight === 2 * 480 + 6)", timeout=15000
            )

            # 7. the folder opened from the Path field asks for its frame rate again (the 5 fps set
            # for it before went with the source)
            text_input(page, "Path").fill(str(photos))
            page.get_by_role("button", name="Open path").click()
            page.wait_for_function("document.body.innerText.includes('8 frame(s) @ 1 fps')", timeout=30000)
            assert "frame rate assumed 1 fps" in body(page) and "pass --" not in body(page)
            assert float(by_label(page, "Frame rate (fps)").input_value()) == 1.0

            # 8. a screen of 1.5 device pixels per CSS pixel and a portrait window: the Frame panel
            # takes the window less the control panel (384 px) and the canvas strip (130 px), so the
            # control panel keeps its width and no strip of the window is left empty
            for (w, h), dpr in (((1280, 720), 1.5), ((900, 1500), 1.0)):
                c2 = browser.new_context(viewport={"width": w, "height": h}, device_scale_factor=dpr)
                c2.add_init_script(HOOKS)
                p2 = c2.new_page()
                p2.goto(server)
                p2.wait_for_function("window.__bg.length >= 1", timeout=30000)
                want = w - 384 - 130
                try:
                    p2.wait_for_function(
                        """(want) => { const im = [...document.images].filter(i => i.alt === "frame").pop();
                        if (!im) return false;
                        const p = im.closest(".mantine-ScrollArea-viewport").getBoundingClientRect();
                        return Math.abs(p.width - want) <= 24; }""",
                        arg=want,
                        timeout=30000,  # a loaded machine lays the dock out late
                    )
                except Exception:  # noqa: BLE001  (the assertion below says what was there)
                    pass
                box = picture_box(p2)
                assert abs(box["panel"][2] - want) <= 24, (w, h, dpr, box)
                p2.screenshot(path=str(shots / f"8-window-{w}x{h}-{dpr}x.png"))
                c2.close()
        finally:
            browser.close()
