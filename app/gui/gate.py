"""The workbench's front door: a small reverse proxy on the public port, viser behind it on a
loopback port of its own.

Every request passes :class:`Gate` before it reaches viser:

- **Host** must be one of the addresses the server answers to (the printed one, its
  ``127.0.0.1`` / ``localhost`` spellings, ``--allow-origin``), so a page whose DNS name was
  re-pointed at this machine gets nothing.
- **Origin**: a WebSocket upgrade whose ``Origin`` header is not one of the allowed origins is
  refused with HTTP 403 before any viser message (a browser always sends ``Origin`` on a
  WebSocket; a script without one still needs the token).
- **Token**: ``/?token=T`` with the launch token redirects to the page at ``/t/T/``, the
  *session path*: the page, and the WebSocket its client opens at ``/t/T`` (viser's client
  connects to the page's own address), carry the token in their path. No cookie is set: a
  browser sends a cookie to every port of a host, so a launch-token cookie would reach any other
  server on 127.0.0.1 that the same browser opens; a path reaches only this one. A request
  without the session path (or ``?token=`` on a WebSocket, or an ``Authorization: token T``
  header) gets a short page saying how to get in, and a WebSocket without it gets 403.
- **Paths**: only plain path segments reach viser (no ``..``, no encoded ``/``, ``\\`` or ``%``
  left after decoding, no empty segments), so no probe can address a file outside its client
  bundle. Only GET exists (anything else is refused by the HTTP layer); there is no HTTP route
  that changes state: all of it goes through the WebSocket.
- **Headers**: pages are not frameable by other origins (``Content-Security-Policy:
  frame-ancestors 'self'``, ``X-Frame-Options: SAMEORIGIN``), ``X-Content-Type-Options:
  nosniff``, ``Referrer-Policy: no-referrer`` (the token never leaks in a Referer).
- **Messages** from the browser are relayed as they are, except a request to open a public
  share URL, which is dropped and reported on the console.

The proxy knows viser only as an HTTP server with a WebSocket on ``/``: it forwards the
subprotocols the browser offers and answers with the one viser picked, so a viser upgrade that
changes its handshake, its bundle or its message set keeps working or fails the gate's tests.

viser's own port is on 127.0.0.1 and answers only requests that carry the gate's secret header
(:func:`inner_guard` puts that check in front of viser's request processing while viser starts
its server). Whether it holds is not assumed: :func:`probe_inner` asks viser's port without the
secret at every start-up and the workbench refuses to start unless the answer is 403.
"""

from __future__ import annotations

import asyncio
import contextlib
import hmac
import http.client
import logging
import re
import sys
import threading
import urllib.parse
from collections.abc import Callable, Iterable, Iterator

import websockets.asyncio.server as _wss
from websockets.asyncio.client import connect as _ws_connect

from uavtune.access import SECURITY_HEADERS, clean_path, default_origins

_ws_serve = _wss.serve  # the gate's own listener, taken before inner_guard wraps it

#: websockets' own log of the gate: a malformed or refused request is answered, not logged
_QUIET = logging.getLogger("uavtune.gate")
_QUIET.addHandler(logging.NullHandler())
_QUIET.propagate = False

#: the header by which viser's port knows a request came through the gate
GATE_HEADER = "X-Uavtune-Gate"

#: the session path's first segment: the page is served at ``/t/TOKEN/`` (module docstring)
SESSION_PREFIX = "/t/"
#: the viser messages a browser may not send through the gate (a public share tunnel)
REFUSED_MESSAGES = ("ShareUrlRequest", "ShareUrlDisconnect")
#: the largest WebSocket message accepted from a browser (viser's own limit)
MAX_MESSAGE = 50 * 1024 * 1024


def token_page(port: int) -> bytes:
    return (
        "<!doctype html><html><head><meta charset='utf-8'><title>uavtune: token needed</title></head>"
        "<body style='font-family:sans-serif;max-width:40em;margin:3em auto'>"
        "<h1>uavtune: this workbench needs its launch token</h1>"
        "<p>Open the address that <code>uavtune serve</code> printed when it started, "
        f"<code>http://…:{int(port)}/?token=…</code>, or the address of a tab that is open on it "
        f"(<code>http://…:{int(port)}/t/…/</code>); the token is in the terminal where the server runs.</p>"
        "</body></html>"
    ).encode()


@contextlib.contextmanager
def inner_guard(secret: str) -> Iterator[list[bool]]:
    """While viser starts its server (inside this block): every WebSocket server started gets a
    first check that answers 403 to a request without ``GATE_HEADER: secret``, then viser's own
    request processing. Yields a list that holds True once a server was started so."""
    wrapped: list[bool] = []

    def serve(*args, **kwargs):
        theirs = kwargs.get("process_request")

        def check(connection, request):
            if not hmac.compare_digest(request.headers.get(GATE_HEADER, "").encode(), secret.encode()):
                return connection.respond(403, "only through the uavtune gate\n")
            return theirs(connection, request) if theirs is not None else None

        kwargs["process_request"] = check
        wrapped.append(True)
        return _ws_serve(*args, **kwargs)

    _wss.serve = serve
    try:
        yield wrapped
    finally:
        _wss.serve = _ws_serve


def probe_inner(port: int) -> int:
    """The HTTP status viser's port gives a request without the gate's secret (403 when guarded)."""
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=5)
    try:
        conn.request("GET", "/")
        return conn.getresponse().status
    finally:
        conn.close()


def host_key(header: str | None) -> str:
    """A Host header as the gate compares it (lower case, with the port): a browser leaves out
    the scheme's default port (``Host: 127.0.0.1`` for a server on port 80)."""
    host = (header or "").strip().lower()
    if host and not re.search(r":\d+$", host):
        host = f"{host}:80"
    return host


class Gate:
    """The public listener in front of viser (module docstring). ``start()`` binds ``port`` (or
    the next free one of ``tries``) in a thread of its own; ``port`` is then the bound one."""

    def __init__(
        self,
        host: str,
        port: int,
        inner_port: int,
        *,
        secret: str,
        token: str | None,
        origins: Iterable[str],
        on_refused: Callable[[str], None] | None = None,
        tries: int = 100,
        max_upload: int | None = None,
    ):
        self.host = host
        self.port = port
        self.inner_port = inner_port
        self.secret = secret
        self.token = token
        self.extra_origins = list(origins)
        self.origins: set[str] = set()
        self.hosts: set[str] = set()
        self.on_refused = on_refused or (lambda msg: print(f"uavtune: {msg}", file=sys.stderr, flush=True))
        self.tries = tries
        #: the largest upload (bytes) a browser may start; its parts are counted against what it declared
        self.max_upload = max_upload
        self._cache: dict[tuple[str, bool], tuple[int, dict[str, str], bytes]] = {}
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop: asyncio.Event | None = None
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None
        self._reported: set[str] = set()

    # -- start / stop ----------------------------------------------------------------------
    def start(self) -> None:
        ready = threading.Event()
        self._thread = threading.Thread(target=self._run, args=(ready,), name="uavtune-gate", daemon=True)
        self._thread.start()
        ready.wait()
        if self._error is not None:
            raise self._error

    def stop(self) -> None:
        if self._loop is not None and self._stop is not None:
            self._loop.call_soon_threadsafe(self._stop.set)
        if self._thread is not None:
            self._thread.join(timeout=5)

    def _run(self, ready: threading.Event) -> None:
        loop = asyncio.new_event_loop()
        self._loop = loop
        try:
            loop.run_until_complete(self._main(ready))
        except BaseException as e:  # surfaced by start()
            self._error = e
            ready.set()
        finally:
            loop.close()

    async def _main(self, ready: threading.Event) -> None:
        self._stop = asyncio.Event()
        last: OSError | None = None
        for port in range(self.port, self.port + self.tries):
            try:
                server = await _ws_serve(
                    self._relay,
                    self.host,
                    port,
                    process_request=self._check,
                    select_subprotocol=lambda conn, offered: getattr(conn, "upstream_subprotocol", None),
                    max_size=MAX_MESSAGE,
                    compression=None,
                    server_header=None,
                    logger=_QUIET,
                )
            except OSError as e:
                last = e
                continue
            self.port = server.sockets[0].getsockname()[1] if server.sockets else port
            break
        else:
            raise OSError(f"--port {self.port}: this port and the next {self.tries - 1} are in use ({last})")
        self.origins = set(default_origins(self.host, self.port, self.extra_origins))
        self.hosts = {urllib.parse.urlsplit(o).netloc for o in self.origins}
        ready.set()
        prefetch = asyncio.create_task(self._prefetch())  # the first page load finds the page ready
        async with server:
            await self._stop.wait()
        prefetch.cancel()

    async def _prefetch(self) -> None:
        try:
            await self._fetch("/", True)
        except OSError:
            pass  # fetched again on the first request

    # -- the checks --------------------------------------------------------------------------
    def _good(self, given: str) -> bool:
        return hmac.compare_digest(given.encode(), self.token.encode())

    def _has_token(self, request, query: dict[str, list[str]]) -> bool:
        """The token in ``?token=`` (``query``) or an ``Authorization: token T`` header."""
        if self.token is None:
            return True
        given = list(query.get("token", []))
        auth = request.headers.get("Authorization", "")
        if auth.lower().startswith("token "):
            given.append(auth[6:].strip())
        return any(self._good(g) for g in given)

    def _session(self, raw_path: str) -> str | None:
        """The rest of a path under the session path ``/t/TOKEN`` (``/`` for the page itself), or
        None when the path is not under it (always the path itself without a token)."""
        if self.token is None:
            return raw_path
        path = raw_path.partition("?")[0].partition("#")[0]
        if not path.startswith(SESSION_PREFIX):
            return None
        key, sep, rest = path[len(SESSION_PREFIX) :].partition("/")
        if not self._good(key):
            return None
        return "/" + rest if sep else "/"

    async def _check(self, connection, request):
        from websockets.datastructures import Headers
        from websockets.http11 import Response

        def respond(status: int, reason: str, body: bytes, ctype="text/plain; charset=utf-8", extra=()):
            h = Headers({"Content-Type": ctype, "Content-Length": str(len(body)), "Connection": "close"})
            for k, v in SECURITY_HEADERS.items():
                h[k] = v
            for k, v in extra:
                h[k] = v
            return Response(status, reason, h, body)

        host = host_key(request.headers.get("Host"))
        if host not in self.hosts:
            return respond(403, "Forbidden", f"uavtune: unknown host {host or '(none)'}\n".encode())
        query = urllib.parse.parse_qs(urllib.parse.urlsplit(request.path).query)
        upgrade = "websocket" in (request.headers.get("Upgrade") or "").lower()
        if upgrade:
            origin = request.headers.get("Origin")
            if origin is not None and origin.lower() not in self.origins:
                if origin not in self._reported:  # once per origin: a page may retry forever
                    self._reported.add(origin)
                    self.on_refused(f"refused a WebSocket from origin {origin}")
                return respond(403, "Forbidden", f"uavtune: origin {origin} is not allowed\n".encode())
            if self._session(request.path) is None and not self._has_token(request, query):
                return respond(403, "Forbidden", b"uavtune: the launch token is missing or wrong\n")
            return await self._open_upstream(connection, request, respond)
        if self.token is not None and "token" in query:
            if clean_path(request.path) is None or not self._has_token(request, {"token": query["token"]}):
                return respond(403, "Forbidden", token_page(self.port), "text/html; charset=utf-8")
            return respond(303, "See Other", b"", extra=(("Location", f"{SESSION_PREFIX}{self.token}/"),))
        rest = self._session(request.path)
        if rest is None and self._has_token(request, {}):  # an Authorization header: the path as it is
            rest = request.path
        if rest is None:
            return respond(403, "Forbidden", token_page(self.port), "text/html; charset=utf-8")
        path = clean_path(rest)
        if path is None:
            return respond(404, "Not Found", b"not found\n")
        gz = "gzip" in (request.headers.get("Accept-Encoding") or "")
        try:
            status, headers, body = await self._fetch(path, gz)
        except OSError:
            return respond(502, "Bad Gateway", b"uavtune: the workbench is not reachable\n")
        extra = [(k, v) for k, v in headers.items() if k in ("content-encoding",)]
        return respond(
            status, "OK" if status == 200 else "Error", body, headers.get("content-type", "text/plain"), extra
        )

    async def _fetch(self, path: str, gz: bool) -> tuple[int, dict[str, str], bytes]:
        """GET ``path`` from viser (its client bundle is static: kept after the first fetch)."""
        key = (path, gz)
        if key in self._cache:
            return self._cache[key]
        reader, writer = await asyncio.open_connection("127.0.0.1", self.inner_port)
        try:
            enc = "Accept-Encoding: gzip\r\n" if gz else ""
            writer.write(
                f"GET {path} HTTP/1.1\r\nHost: 127.0.0.1:{self.inner_port}\r\n{GATE_HEADER}: {self.secret}\r\n"
                f"{enc}Connection: close\r\n\r\n".encode()
            )
            await writer.drain()
            head = await reader.readuntil(b"\r\n\r\n")
            lines = head.decode("latin-1").split("\r\n")
            status = int(lines[0].split()[1])
            headers = {}
            for line in lines[1:]:
                k, sep, v = line.partition(":")
                if sep:
                    headers[k.strip().lower()] = v.strip()
            n = headers.get("content-length")
            body = await (reader.readexactly(int(n)) if n is not None else reader.read())
        finally:
            writer.close()
        result = (status, headers, body)
        if status == 200:
            self._cache[key] = result
        return result

    async def _open_upstream(self, connection, request, respond):
        offered = [p.strip() for h in request.headers.get_all("Sec-WebSocket-Protocol") for p in h.split(",")]
        try:
            up = await _ws_connect(
                f"ws://127.0.0.1:{self.inner_port}/",
                additional_headers={GATE_HEADER: self.secret},
                subprotocols=[p for p in offered if p] or None,
                max_size=None,
                compression=None,
                open_timeout=10,
                user_agent_header=None,
            )
        except Exception:
            return respond(502, "Bad Gateway", b"uavtune: the workbench is not reachable\n")
        connection.upstream = up
        connection.upstream_subprotocol = up.subprotocol
        connection.relayed = False
        # a handshake that fails after this point never reaches _relay: close viser's side then
        asyncio.get_running_loop().call_later(30, self._reap, connection)
        return None

    @staticmethod
    def _reap(connection) -> None:
        if not connection.relayed:
            asyncio.ensure_future(connection.upstream.close())

    # -- the relay -----------------------------------------------------------------------------
    async def _relay(self, connection) -> None:
        connection.relayed = True
        up = connection.upstream

        uploads: dict[str, list[int] | None] = {}  # this connection's uploads: declared, received bytes

        async def browser_to_viser():
            async for msg in connection:
                if not isinstance(msg, bytes):
                    continue  # viser's client sends binary frames only
                if self._refused(msg) or self._upload_refused(msg, uploads):
                    continue
                await up.send(msg)

        async def viser_to_browser():
            async for msg in up:
                await connection.send(msg)

        tasks = [asyncio.create_task(browser_to_viser()), asyncio.create_task(viser_to_browser())]
        try:
            await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
        finally:
            for t in tasks:
                t.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)
            await up.close()
            await connection.close()

    def _upload_refused(self, msg: bytes, uploads: dict) -> bool:
        """An upload over ``max_upload`` is refused when it starts (viser would hold it all in
        memory before the workbench could look at its size), and a part beyond what its upload
        declared is dropped with the rest of that upload."""
        if self.max_upload is None or b"FileTransfer" not in msg:
            return False
        import msgspec

        try:
            m = msgspec.msgpack.decode(msg)
            kind, uuid = m.get("type"), str(m.get("transfer_uuid"))
        except Exception:
            return False  # not a message this check reads: viser decides
        if kind == "FileTransferStartUpload":
            size = m.get("size_bytes")
            if not isinstance(size, int) or isinstance(size, bool) or not 0 <= size <= self.max_upload:
                uploads[uuid] = None
                mb = f"{size / 1e6:.1f} MB" if isinstance(size, int) else f"size {size!r}"
                self.on_refused(f"refused an upload of {mb}: over the upload limit of {self.max_upload / 1e6:g} MB")
                return True
            uploads[uuid] = [size, 0]
        elif kind == "FileTransferPart":
            if uuid not in uploads:
                return False  # not an upload this connection started through the gate: viser ignores it
            st = uploads[uuid]
            if st is None:
                return True
            st[1] += len(m.get("content") or b"")
            if st[1] > st[0]:
                uploads[uuid] = None
                self.on_refused(f"refused an upload sending more than the {st[0]} bytes it declared")
                return True
        return False

    def _refused(self, msg: bytes) -> bool:
        if not any(name.encode() in msg for name in REFUSED_MESSAGES):
            return False  # the common case: no decoding
        import msgspec

        try:
            kind = msgspec.msgpack.decode(msg).get("type")
        except Exception:
            return True  # names a refused message but is not one viser could read either
        if kind in REFUSED_MESSAGES:
            self.on_refused("refused a request to open a public share URL (the workbench is never tunnelled)")
            return True
        return False
