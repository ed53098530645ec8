"""The Tune folder in chromium: start a short study, watch the trials come in, apply one to B."""

from __future__ import annotations

import time

import pytest

from tests.gui.test_browser import CHROMIUM, CHROMIUM_ARGS, server, sync_playwright  # noqa: F401
from tests.gui.test_browser import pytestmark as _browser_marks

pytestmark = list(_browser_marks)
pytest.importorskip("optuna")


def test_tune_in_the_browser_fills_the_plot_and_sets_b(server, tmp_path):  # noqa: F811
    url, _, proc = server
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1400, "height": 900})
            page.goto(url)
            page.get_by_text("Tune", exact=True).first.wait_for(timeout=30000)
            page.get_by_text("Tune", exact=True).first.click()
            page.get_by_role("button", name="Start tuning").wait_for(timeout=30000)
            trials = page.get_by_label("Trials")
            trials.fill("3")
            trials.press("Enter")
            page.get_by_role("button", name="Start tuning").click()
            # the study runs at a lower priority than the tab: on a busy machine its trials wait
            deadline = time.monotonic() + 420
            while time.monotonic() < deadline and "done: " not in page.inner_text("body"):  # finished, or stopped
                time.sleep(1.0)
            body = page.inner_text("body")
            log = "".join(proc.lines[-60:])
            assert "done: 3 of 3 trials finished" in body and "best so far: trial" in body, (
                f"{body}\n--- server:\n{log}"
            )
            assert (proc.home / "studies" / "workbench.db").is_file()  # the study went to the server's user folder
            assert page.get_by_text("error of each trial").count() >= 1  # the plot is there
            page.get_by_role("button", name="Apply to B").click()
            page.get_by_text("is set B: compare it with A").wait_for(timeout=30000)
            page.screenshot(path=str(tmp_path / "tune.png"))
        finally:
            browser.close()
