"""The gate in a real browser (Debian's chromium, Playwright): the workbench URL with its token
works (at the session path, with no cookie), without it only the token page shows; a page served
from another origin (another port of 127.0.0.1), in the same browser that has the workbench open,
tries a WebSocket to the workbench and frames it: the socket is refused before any message, the
frame does not render, and none of the browser's requests to that server carries the token."""

from __future__ import annotations

import json
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from types import SimpleNamespace

import pytest

from tests.gui.test_browser import CHROMIUM, CHROMIUM_ARGS, HOOKS, pytestmark, sync_playwright  # noqa: F401  (the same skips)
from tests.gui.test_gate import Served, free_port

ATTACK_PAGE = """<!doctype html><html><body>
<script>
window.events = [];
const ws = new WebSocket(%(ws)s, [%(proto)s]);
ws.onopen = () => events.push("open");
ws.onmessage = () => events.push("message");
ws.onerror = () => events.push("error");
ws.onclose = (e) => events.push("close");
</script>
<iframe id="wb" src=%(page)s width="900" height="500"></iframe>
</body></html>"""


@pytest.fixture(scope="module")
def served():
    s = Served()
    yield s
    s.stop()


@pytest.fixture
def attacker(served):
    """A page on another origin (another port of 127.0.0.1, as any site could be)."""
    import viser

    base = served.url.split("?")[0]
    body = ATTACK_PAGE % {
        "ws": json.dumps(f"ws://127.0.0.1:{served.port}/"),
        "proto": json.dumps(f"viser-v{viser.__version__}"),
        "page": json.dumps(base),
    }

    seen: list[str] = []  # every request the browser sent to this server, with its headers

    class Page(BaseHTTPRequestHandler):
        def do_GET(self):  # noqa: N802 - http.server API
            seen.append(f"{self.requestline}\n{self.headers}")
            data = body.encode()
            self.send_response(200)
            self.send_header("Content-Type", "text/html; charset=utf-8")
            self.send_header("Content-Length", str(len(data)))
            self.end_headers()
            self.wfile.write(data)

        def log_message(self, *a):
            pass

    httpd = ThreadingHTTPServer(("127.0.0.1", free_port()), Page)
    threading.Thread(target=httpd.serve_forever, daemon=True).start()
    yield SimpleNamespace(url=f"http://127.0.0.1:{httpd.server_address[1]}/", seen=seen)
    httpd.shutdown()
    httpd.server_close()


def test_only_the_workbench_own_page_gets_in(served, attacker, tmp_path):
    base = served.url.split("?")[0]
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            ctx = browser.new_context(viewport={"width": 1280, "height": 720})
            ctx.add_init_script(HOOKS)
            page = ctx.new_page()
            # without the token: the page saying how to get in, no GUI
            page.goto(base)
            assert "needs its launch token" in page.inner_text("body")
            page.wait_for_timeout(1000)
            assert page.evaluate("window.__bg.length") == 0 and page.locator("canvas").count() == 0
            # with the token: the workbench paints its first frame at its session path, no cookie set
            token = served.url.split("token=")[1]
            page.goto(served.url)
            page.wait_for_function("window.__bg.length >= 1", timeout=20000)
            assert page.url.split("?")[0] == f"{base}t/{token}/"  # viser's client adds ?websocket=
            assert not any(token in c["value"] for c in ctx.cookies()), ctx.cookies()
            page.screenshot(path=str(tmp_path / "workbench.png"))
            # the other origin, in the same browser
            evil = ctx.new_page()
            evil.goto(attacker.url)
            evil.wait_for_function("window.events.includes('close')", timeout=10000)
            evil.wait_for_timeout(1500)  # a message would have come by now
            events = evil.evaluate("window.events")
            assert "open" not in events and "message" not in events, events
            assert "error" in events
            frame = evil.frame_locator("#wb")
            assert frame.locator("text=needs its launch token").count() == 0
            framed = [f for f in evil.frames if f is not evil.main_frame]
            assert framed and all(not f.url.startswith(base) for f in framed), [f.url for f in framed]
            assert frame.locator("canvas").count() == 0
            evil.screenshot(path=str(tmp_path / "attacker.png"))
            # the workbench still serves its own tab
            n = page.evaluate("window.__bg.length")
            page.reload()
            page.wait_for_function("window.__bg.length >= 1", timeout=20000)
            assert n >= 1
        finally:
            browser.close()
    assert attacker.seen and not any(token in r for r in attacker.seen), attacker.seen
    assert "refused a WebSocket from origin " + attacker.url.rstrip("/") in served.output()
    assert Path(tmp_path / "attacker.png").is_file()
