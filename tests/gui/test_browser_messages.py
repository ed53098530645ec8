"""Refusals as the user sees them in chromium: a 5000-character path and an uploaded preset that is
not valid each bring a notification naming the field (or the file) and what was expected, beside
viser's own "File uploaded successfully"; the tab keeps working."""

from __future__ import annotations

from tests.gui.test_browser import (  # noqa: F401  (server: a fixture; pytestmark: the browser tests' skips)
    CHROMIUM,
    CHROMIUM_ARGS,
    HOOKS,
    pytestmark,
    server,
    sync_playwright,
    text_input,
)


def _notified(page, *parts: str, timeout: int = 15000) -> None:
    page.wait_for_function(
        "(parts) => parts.every(p => document.body.innerText.includes(p))", arg=list(parts), timeout=timeout
    )


def test_refusals_are_notified_in_the_page(server):  # noqa: F811
    url, _, proc = server
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1400, "height": 850})
            page.add_init_script(HOOKS)
            page.goto(url)
            page.wait_for_function("document.body.innerText.includes('ms per stage')", timeout=30000)

            field = text_input(page, "Path")
            field.fill("x" * 5000)
            field.press("Tab")
            page.wait_for_timeout(300)  # the field's value travels to the server
            page.get_by_role("button", name="Open path").click()
            _notified(page, "Path: xxxxxxxxxx", "(5000 characters): too long, expected a video")

            page.get_by_text("Presets", exact=True).click()
            page.locator('input[type=file][accept="application/json"]').set_input_files(
                files=[{"name": "broken.json", "mimeType": "application/json", "buffer": b'{"schema": 1, "pip'}]
            )
            _notified(page, "broken.json: not valid JSON at line 1")
            page.locator('input[type=file][accept="application/json"]').set_input_files(
                files=[
                    {
                        "name": "range.json",
                        "mimeType": "application/json",
                        "buffer": b'{"schema": 1, "pipeline": "groundspeed.corners", "params": {"max_corners": 5}}',
                    }
                ]
            )
            _notified(page, "range.json: max_corners = 5 is not valid: expected an integer in [")
            body = page.inner_text("body")
            assert "internal error" not in body
            assert "groundspeed.corners" in body  # still the pipeline it was
        finally:
            browser.close()
    assert proc.poll() is None, "the server died"
