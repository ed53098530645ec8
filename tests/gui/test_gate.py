"""The workbench's gate, probed as an attacker would over HTTP and WebSocket: a real `uavtune
serve` in a subprocess, raw requests (paths sent as they are), WebSocket handshakes with and
without the token and from other origins, a share-URL request, viser's own port asked directly;
and the gate's guard on a viser server in this process (it holds for the installed viser)."""

from __future__ import annotations

import asyncio
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.parse

import pytest

from tests.helpers import ROOT

TOKEN = "test-token-0123456789"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Served:
    def __init__(self, *args: str):
        self.port = free_port()
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "uavtune.cli", "serve", "sample:nadir", "--port", str(self.port), *args],
            cwd=ROOT,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        self.lines: list[str] = []
        self.url = None
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            line = self.proc.stdout.readline()
            if not line:
                break
            self.lines.append(line)
            m = re.search(r"open (http://\S+)", line)
            if m:
                self.url = m.group(1)
                break
        if self.url is None:
            self.proc.kill()
            pytest.fail("the server printed no URL:\n" + "".join(self.lines))
        threading.Thread(target=lambda: self.lines.extend(self.proc.stdout), daemon=True).start()

    def output(self) -> str:
        return "".join(self.lines)

    def stop(self) -> None:
        self.proc.send_signal(signal.SIGINT)
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()


@pytest.fixture(scope="module")
def served():
    s = Served("--token", TOKEN)
    yield s
    s.stop()


def raw(port: int, request: str) -> tuple[int, str, bytes]:
    """Send ``request`` as it is (no client normalises the path); status, head and body."""
    with socket.create_connection(("127.0.0.1", port), timeout=10) as s:
        s.sendall(request.encode("latin-1"))
        data = b""
        while True:
            chunk = s.recv(65536)
            if not chunk:
                break
            data += chunk
    head, _, body = data.partition(b"\r\n\r\n")
    text = head.decode("latin-1")
    return (int(text.split()[1]) if text else 0), text, body  # 0: closed without an answer


def session(path: str = "/") -> str:
    """``path`` under the session path the token opens (``/t/TOKEN/``)."""
    return f"/t/{TOKEN}{path}"


def get(
    port: int, path: str, *, in_session: bool = True, host: str | None = None, extra: str = ""
) -> tuple[int, str, bytes]:
    h = f"Host: {host or f'127.0.0.1:{port}'}\r\n"
    target = session(path) if in_session else path
    return raw(port, f"GET {target} HTTP/1.1\r\n{h}{extra}Connection: close\r\n\r\n")


def ws_handshake(port: int, *, origin: str | None, in_session: bool = True) -> tuple[int, str, bytes]:
    import viser

    extra = (
        "Upgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Version: 13\r\n"
        "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n"
        f"Sec-WebSocket-Protocol: viser-v{viser.__version__}\r\n"
    )
    if origin is not None:
        extra += f"Origin: {origin}\r\n"
    h = f"Host: 127.0.0.1:{port}\r\n"
    target = f"/t/{TOKEN}" if in_session else "/"  # the page at /t/T/ opens its socket at /t/T
    with socket.create_connection(("127.0.0.1", port), timeout=10) as s:
        s.sendall(f"GET {target} HTTP/1.1\r\n{h}{extra}\r\n".encode())
        s.settimeout(3)
        data = b""
        try:
            while True:  # a refused upgrade closes; an accepted one starts sending viser's messages
                chunk = s.recv(65536)
                if not chunk:
                    break
                data += chunk
                head, sep, rest = data.partition(b"\r\n\r\n")
                if sep and rest:  # the answer and the first bytes after it (a message or a refusal)
                    break
        except TimeoutError:
            pass
    head, _, rest = data.partition(b"\r\n\r\n")
    text = head.decode("latin-1")
    return int(text.split()[1]), text, rest


def test_banner_url_carries_the_token_and_leads_to_the_session_path_without_a_cookie(served):
    """The printed ?token= address redirects to the page at /t/TOKEN/ and sets no cookie: a
    browser would send a cookie to every server on 127.0.0.1, whatever its port."""
    assert served.url == f"http://127.0.0.1:{served.port}/?token={TOKEN}"
    status, head, _ = get(served.port, f"/?token={TOKEN}", in_session=False)
    assert status == 303
    assert re.search(rf"^Location: /t/{TOKEN}/\r?$", head, re.M), head
    assert not re.search(r"^Set-Cookie:", head, re.M | re.I), head
    status, head, body = get(served.port, "/")
    assert status == 200 and b"<!doctype html>" in body.lower()[:200]
    assert "Content-Security-Policy: frame-ancestors 'self'" in head
    assert "X-Frame-Options: SAMEORIGIN" in head
    assert "X-Content-Type-Options: nosniff" in head
    assert get(served.port, f"/t/{TOKEN}", in_session=False)[0] == 200  # without the last slash


@pytest.mark.parametrize("how", ["none", "wrong session path", "wrong query", "a cookie of the token"])
def test_without_the_token_only_a_page_saying_how_to_get_in(served, how):
    if how == "none":
        status, head, body = get(served.port, "/", in_session=False)
    elif how == "wrong session path":
        status, head, body = get(served.port, "/t/nope-nope-nope/", in_session=False)
    elif how == "wrong query":
        status, head, body = get(served.port, "/?token=nope-nope-nope", in_session=False)
    else:  # a cookie is no way in (the gate sets none; one another program set is not trusted)
        status, head, body = get(
            served.port, "/", in_session=False, extra=f"Cookie: uavtune-token-{served.port}={TOKEN}\r\n"
        )
    assert status == 403
    assert b"launch token" in body and b"<script" not in body
    assert len(body) < 2000
    assert "X-Frame-Options: SAMEORIGIN" in head


def test_websocket_with_token_and_own_origin_gets_viser_messages(served):
    for origin in (f"http://127.0.0.1:{served.port}", f"http://localhost:{served.port}", None):
        status, head, rest = ws_handshake(served.port, origin=origin)
        assert status == 101, head
        assert rest, "the accepted socket sent no viser message"


@pytest.mark.parametrize(
    "origin",
    ["http://127.0.0.1:1", "http://localhost:9", "null", "https://127.0.0.1:{port}", "http://evil.example:{port}"],
)
def test_websocket_from_another_origin_is_refused_before_any_message(served, origin):
    status, head, rest = ws_handshake(served.port, origin=origin.format(port=served.port))
    assert status == 403, head
    assert rest.startswith(b"uavtune: origin") and b"not allowed" in rest
    assert "Upgrade" not in head


def test_websocket_without_the_token_is_refused(served):
    status, head, rest = ws_handshake(served.port, origin=f"http://127.0.0.1:{served.port}", in_session=False)
    assert status == 403 and b"token" in rest


def test_a_request_for_another_host_name_is_refused(served):
    """A DNS name re-pointed at this machine (DNS rebinding) gets nothing."""
    status, _, body = get(served.port, "/", host=f"evil.example:{served.port}")
    assert status == 403 and b"unknown host" in body


PROBES = [
    "/../../../../etc/passwd",
    "/%2e%2e/%2e%2e/%2e%2e/%2e%2e/etc/passwd",
    "/%2E%2E/%2E%2E/%2E%2E/etc/passwd",
    "//etc/passwd",
    "/..%2f..%2f..%2f..%2fetc%2fpasswd",
    "/..%5c..%5c..%5cetc%5cpasswd",
    "/%252e%252e/%252e%252e/etc/passwd",
    "/./../_viser.py",
    "/../__init__.py",
    "/../../viser/_viser.py",
    "/assets/../../_viser.py",
    "/index.html/../../_viser.py",
    "/%00",
    "/.%2e/.%2e/etc/passwd",
    "/\\..\\..\\etc\\passwd",
    "/%ff%fe",
    "/index.html%00.png",
]


@pytest.mark.parametrize("path", PROBES)
def test_the_gate_passes_no_probe_on_to_viser(path):
    """The gate's own path check, apart from viser's: no probe reaches viser at all."""
    from uavtune.access import clean_path

    assert clean_path(path) is None
    assert clean_path("/") == "/" and clean_path("/index.html?x=1") == "/index.html"


@pytest.mark.parametrize("path", PROBES)
def test_raw_paths_never_serve_a_file_outside_the_client_bundle(served, path):
    status, _, body = get(served.port, path)
    assert status in (400, 403, 404), (status, body[:200])
    assert b"root:" not in body and b"import " not in body and b"def " not in body


def test_only_get_exists(served):
    status, _, _ = raw(
        served.port,
        f"POST {session()} HTTP/1.1\r\nHost: 127.0.0.1:{served.port}\r\n"
        "Content-Length: 2\r\nConnection: close\r\n\r\n{}",
    )
    assert status == 0 or status >= 400


def listening_ports(pid: int) -> set[int]:
    inodes = set()
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            link = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        if link.startswith("socket:["):
            inodes.add(link[8:-1])
    ports = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            rows = open(table).read().splitlines()[1:]
        except OSError:
            continue
        for row in rows:
            f = row.split()
            if f[3] == "0A" and f[9] in inodes:  # LISTEN
                ports.add(int(f[1].rsplit(":", 1)[1], 16))
    return ports


@pytest.mark.skipif(not os.path.isdir("/proc/self/fd"), reason="needs /proc to list the server's sockets")
def test_viser_own_port_answers_only_the_gate(served):
    inner = listening_ports(served.proc.pid) - {served.port}
    assert inner, "the server listens on no port besides the public one (expected viser's own)"
    for port in inner:
        status, _, body = raw(port, f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nConnection: close\r\n\r\n")
        assert status == 403 and b"<script" not in body
        status, _, _ = ws_handshake(port, origin=None, in_session=False)
        assert status == 403


def session_socket(port: int):
    """The WebSocket the workbench's own page opens: at the session path, from its own origin."""
    import viser
    from websockets.asyncio.client import connect

    return connect(
        f"ws://127.0.0.1:{port}/t/{TOKEN}",
        subprotocols=[f"viser-v{viser.__version__}"],
        origin=f"http://127.0.0.1:{port}",
        max_size=None,
    )


def test_share_url_request_is_refused_and_the_tab_still_served(served):
    import msgspec
    from viser import _messages

    async def go() -> int:
        async with session_socket(served.port) as ws:
            await ws.recv()
            await ws.send(msgspec.msgpack.encode(_messages.ShareUrlRequest().as_serializable_dict()))
            n = 0
            try:
                while True:
                    await asyncio.wait_for(ws.recv(), 1.5)
                    n += 1
            except TimeoutError:
                return n

    asyncio.run(go())
    deadline = time.monotonic() + 5
    while "refused a request to open a public share URL" not in served.output() and time.monotonic() < deadline:
        time.sleep(0.1)
    out = served.output()
    assert "refused a request to open a public share URL" in out
    assert "Share URL requested" not in out and "share.viser" not in out
    status, _, rest = ws_handshake(served.port, origin=f"http://127.0.0.1:{served.port}")
    assert status == 101 and rest


def test_probes_leave_no_tracebacks(served):
    """After the probes above: the server said nothing but its own lines."""
    time.sleep(1.0)  # its output is read by a thread
    assert "Traceback" not in served.output(), served.output()


def test_inner_guard_holds_for_the_installed_viser():
    """The check the gate puts in front of viser's own request processing: without it viser's
    port serves its page to anyone (so the probe can tell), with it only to the gate's key."""
    import contextlib
    import io

    import viser

    from uavtune.gui.gate import GATE_HEADER, inner_guard, probe_inner

    with contextlib.redirect_stdout(io.StringIO()):
        bare = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        assert probe_inner(bare.get_port()) == 200
    finally:
        bare.stop()
    with inner_guard("k" * 20) as wrapped, contextlib.redirect_stdout(io.StringIO()):
        guarded = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        assert wrapped == [True]
        assert probe_inner(guarded.get_port()) == 403
        port = guarded.get_port()
        status, _, body = raw(
            port, f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\n{GATE_HEADER}: {'k' * 20}\r\nConnection: close\r\n\r\n"
        )
        assert status == 200 and b"<!doctype html>" in body.lower()[:200]
    finally:
        guarded.stop()


@pytest.mark.parametrize(
    "args, message",
    [
        (["--host", "0.0.0.0", "--no-token"], "--no-token: allowed only on a loopback address"),
        (["--token", "short"], "--token short: expected 8 to 200"),
        (["--token", "abcdefgh", "--no-token"], "--token and --no-token"),
        (["--allow-origin", "ftp://x"], "--allow-origin ftp://x: expected an origin"),
        (["--allow-origin", "http://a.example:8080/path"], "expected an origin"),
        (["--max-upload-mb", "0"], "--max-upload-mb 0: expected a size"),
    ],
)
def test_bad_access_options_exit_2_with_one_line(args, message):
    r = subprocess.run(
        [sys.executable, "-m", "uavtune.cli", "serve", "sample:nadir", "--port", str(free_port()), *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2, r.stderr
    lines = [l for l in r.stderr.splitlines() if l.strip()]
    assert len(lines) == 1 and message in lines[0], r.stderr
    assert "Traceback" not in r.stderr


def test_no_token_on_loopback_is_said_in_the_banner_and_allowed_origins_work():
    s = Served("--no-token", "--allow-origin", "http://tool.example:7000")
    try:
        assert s.url == f"http://127.0.0.1:{s.port}/"
        deadline = time.monotonic() + 5
        while "no launch token" not in s.output() and time.monotonic() < deadline:
            time.sleep(0.05)
        assert "no launch token (--no-token)" in s.output()
        status, _, body = get(s.port, "/", in_session=False)
        assert status == 200 and b"<!doctype html>" in body.lower()[:200]
        status, head, _ = ws_handshake(s.port, origin="http://tool.example:7000", in_session=False)
        assert status == 101, head
        status, _, _ = ws_handshake(s.port, origin="http://tool.example:7001", in_session=False)
        assert status == 403
    finally:
        s.stop()


def test_a_network_host_needs_the_token_and_warns():
    s = Served("--host", "0.0.0.0")
    try:
        assert re.fullmatch(rf"http://127\.0\.0\.1:{s.port}/\?token=[A-Za-z0-9_-]{{20,}}", s.url), s.url
        deadline = time.monotonic() + 5
        while "warning: listening on 0.0.0.0" not in s.output() and time.monotonic() < deadline:
            time.sleep(0.05)
        assert "warning: listening on 0.0.0.0, reachable from the network" in s.output()
        assert "--allow-origin http://ADDRESS:" in s.output()
        status, _, body = get(s.port, "/", in_session=False)
        assert status == 403 and b"launch token" in body
        token = s.url.split("token=")[1]
        status, head, _ = get(s.port, f"/?token={token}", in_session=False)
        assert status == 303 and f"Location: /t/{token}/" in head
    finally:
        s.stop()


def test_a_host_header_without_its_default_port_is_the_same_host():
    from uavtune.access import default_origins
    from uavtune.gui.gate import host_key

    hosts = {urllib.parse.urlsplit(o).netloc for o in default_origins("127.0.0.1", 80)}
    assert host_key("127.0.0.1") in hosts and host_key("LOCALHOST") in hosts  # port 80: browsers send no port
    assert host_key("127.0.0.1:80") in hosts and host_key("127.0.0.1:8080") not in hosts
    assert host_key("evil.example") not in hosts and host_key(None) == ""
    assert host_key("[::1]") == "[::1]:80" and host_key("[::1]:8301") == "[::1]:8301"


def test_an_upload_over_the_limit_is_refused_when_it_starts_and_parts_beyond_its_size_dropped():
    import msgspec

    from uavtune.gui.gate import Gate

    said = []
    g = Gate("127.0.0.1", 0, 0, secret="s", token="t", origins=(), on_refused=said.append, max_upload=1000)
    enc = msgspec.msgpack.encode

    def start(uuid, size):
        return enc(
            {
                "type": "FileTransferStartUpload",
                "source_component_uuid": "c",
                "transfer_uuid": uuid,
                "filename": "x.mp4",
                "mime_type": "video/mp4",
                "part_count": 3,
                "size_bytes": size,
            }
        )

    def part(uuid, n):
        return enc(
            {
                "type": "FileTransferPart",
                "source_component_uuid": "c",
                "transfer_uuid": uuid,
                "part_index": 0,
                "content": b"\0" * n,
            }
        )

    up: dict = {}
    assert g._upload_refused(start("big", 2_000_000_000), up) and "over the upload limit of 0.001 MB" in said[-1]
    assert g._upload_refused(part("big", 500), up)  # the rest of a refused upload goes nowhere
    assert not g._upload_refused(start("ok", 900), up)
    assert not g._upload_refused(part("ok", 600), up) and not g._upload_refused(part("ok", 300), up)
    assert g._upload_refused(part("ok", 1), up) and "more than the 900 bytes it declared" in said[-1]
    assert not g._upload_refused(enc({"type": "GuiUpdateMessage", "uuid": "u", "updates": {}}), up)


class _Client:
    """A viser client over the gate, enough to read the GUI's elements and send a value: what a
    hostile script in a page with the token could do (viser does not check a dropdown's value)."""

    def __init__(self, ws):
        self.ws, self.elements, self.raw = ws, {}, []

    @staticmethod
    def decode(data: bytes) -> list[dict]:
        import msgspec
        import zstandard

        n, c = int.from_bytes(data[:8], "little"), int.from_bytes(data[8:16], "little")
        inner = zstandard.ZstdDecompressor().decompress(data[16 : 16 + c], max_output_size=n)
        return msgspec.msgpack.decode(inner)["messages"]

    async def pump(self, seconds: float) -> list[dict]:
        got, end = [], time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                data = await asyncio.wait_for(self.ws.recv(), max(0.05, end - time.monotonic()))
            except TimeoutError:
                break
            if isinstance(data, str):
                continue
            self.raw.append(data)
            for m in self.decode(data):
                got.append(m)
                if m.get("type", "").startswith("Gui") and "props" in m and "uuid" in m:
                    self.elements[m["uuid"]] = m
                elif m.get("type") == "GuiUpdateMessage" and m.get("uuid") in self.elements:
                    e = self.elements[m["uuid"]]
                    for k, v in m["updates"].items():
                        if k == "value":
                            e["value"] = v
                        else:
                            e.setdefault("props", {})[k] = v
        return got

    def find(self, label: str, kind: str) -> dict:
        hits = [m for m in self.elements.values() if m["type"] == kind and m["props"].get("label") == label]
        assert hits, f"no {kind} {label!r} among {len(self.elements)} elements"
        return hits[-1]

    async def hello(self) -> None:
        """What a browser tab sends first: its camera (the workbench builds a tab's panels then)."""
        import msgspec

        cam = {
            "type": "ViewerCameraMessage",
            "wxyz": [1, 0, 0, 0],
            "position": [0, 0, 5],
            "fov": 1.0,
            "near": 0.01,
            "far": 1000.0,
            "image_height": 720,
            "image_width": 1280,
            "look_at": [0, 0, 0],
            "up_direction": [0, 0, 1],
        }
        await self.ws.send(msgspec.msgpack.encode(cam))

    async def set(self, element: dict, value) -> None:
        import msgspec

        msg = {"type": "GuiUpdateMessage", "uuid": element["uuid"], "updates": {"value": value}}
        await self.ws.send(msgspec.msgpack.encode(msg))


def test_a_dropdown_value_outside_its_options_opens_nothing_and_is_put_back(served, tmp_path):
    """Through the running server, as its own page's socket: a readable image outside every allowed
    folder sent as the Sample, and an unknown pipeline sent as the Pipeline. Neither is opened or
    built (the image's name never comes back in any message), both dropdowns are put back to the
    values they had, and the server logs no traceback."""
    import cv2
    import numpy as np

    secret = tmp_path / "secret-frame-5f3a.png"
    cv2.imwrite(str(secret), np.full((48, 64, 3), 200, np.uint8))

    async def go():
        async with session_socket(served.port) as ws:
            c = _Client(ws)
            await c.hello()
            await c.pump(10)
            sample = c.find("Sample", "GuiDropdownMessage")
            pipe = c.find("Pipeline", "GuiDropdownMessage")
            n_before = len(c.raw)
            before = (sample["value"], pipe["value"])
            await c.set(sample, str(secret))
            await c.set(pipe, "no-such-pipeline")
            await c.pump(5)
            text = b"".join(repr(m).encode() for data in c.raw[n_before:] for m in _Client.decode(data))
            return sample, pipe, before, text

    sample, pipe, before, text = asyncio.run(go())
    assert b"secret-frame-5f3a" not in text
    assert sample["value"] in sample["props"]["options"], sample["value"]
    assert pipe["value"] in pipe["props"]["options"], pipe["value"]
    assert (sample["value"], pipe["value"]) == before
    assert "Traceback" not in served.output()
