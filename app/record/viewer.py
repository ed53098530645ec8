"""Reviewing a recording: Rerun's web viewer served on this machine (``uavtune view``).

Analytics. Writing a recording from the Python SDK starts no analytics. The Rerun
viewer processes (``rerun`` CLI: native viewer, web-viewer server) read the analytics switch
of ``re_analytics``: off when the environment variable ``CI`` is set (to anything), or after
``rerun analytics disable`` (``analytics_enabled: false`` in ``~/.config/rerun/analytics.json``);
``FORCE_RERUN_ANALYTICS=1`` forces it on. There is no ``RERUN_ANALYTICS`` variable. The web
viewer running *in the browser* has its own sender (to ``https://tel.rerun.io``) that no
environment variable reaches. :func:`view` therefore starts the ``rerun`` process with ``CI=1``
and serves the web viewer through a local proxy whose Content-Security-Policy only allows
connections to this machine. In Chromium the page then reports its blocked attempts to post to
``https://tel.rerun.io/api/pog`` and to ask ``api.github.com`` for the latest release; it also
fetches no web fonts, so it needs no internet. ``UAVTUNE_RERUN_ANALYTICS=1`` opts back in (no
``CI``, telemetry host allowed).

Access. The proxy answers only GET for its own host names (``127.0.0.1`` and ``localhost`` with
its port): a request from another origin, for another host name (DNS rebinding), a WebSocket
upgrade and a path that is not plain segments are refused, and its pages cannot be framed by
other origins (``uavtune.access``). The recording itself is served by the ``rerun`` process's
gRPC port on 127.0.0.1, which the proxy does not front.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
import warnings
from pathlib import Path

from uavtune.access import SECURITY_HEADERS, clean_path, default_origins
from uavtune.errors import UserError


# -- viewing -------------------------------------------------------------------------------------
def analytics_opt_in() -> bool:
    return os.environ.get("UAVTUNE_RERUN_ANALYTICS", "").strip().lower() in ("1", "true", "yes", "on")


def viewer_env() -> dict[str, str]:
    """Environment for a ``rerun`` process we start: analytics off (``CI`` set) unless opted in."""
    env = dict(os.environ)
    if not analytics_opt_in():
        env["CI"] = env.get("CI") or "1"
        env.pop("FORCE_RERUN_ANALYTICS", None)
    return env


def rerun_executable() -> str | None:
    """The ``rerun`` CLI: the one in the rerun-sdk wheel (rerun_cli), else on PATH."""
    try:
        import rerun_cli

        exe = Path(rerun_cli.__file__).parent / ("rerun.exe" if os.name == "nt" else "rerun")
        if exe.is_file() and os.access(exe, os.X_OK):
            return str(exe)
    except ImportError:
        pass
    return shutil.which("rerun")


def _check_rrd(file: str | os.PathLike) -> Path:
    """``file`` as a Path when it holds a Rerun recording, else UserError (one line).

    A recording without its footer (a writer that stopped early, a copy cut short, or a file
    written without one) is still shown: Rerun reads it up to its last complete message. Rerun's
    own warning about it spans several lines and quotes its source; it is replaced by one line on
    stderr (``uavtune: warning: FILE: ...``), as for a cut video."""
    p = Path(file)
    if not p.exists():
        raise UserError(f"{file}: no such file")
    if p.is_dir():
        raise UserError(f"{file}: is a folder, expected a .rrd recording")
    if not os.access(p, os.R_OK):
        raise UserError(f"{file}: no permission to read it")
    try:
        from rerun.chunk import RrdReader

        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            recordings = RrdReader(str(p)).recordings()
        if not recordings:
            raise UserError(f"{file}: holds no Rerun recording")
    except UserError:
        raise
    except Exception as e:
        raise UserError(
            f"{file}: not a Rerun recording ({str(e).splitlines()[0] if str(e) else type(e).__name__})"
        ) from None
    texts = [str(w.message) for w in caught if w.category.__name__ == "RerunWarning"]
    if any("footer" in t.lower() for t in texts):
        print(
            f"uavtune: warning: {file}: the recording has no footer: it was cut short or damaged (or written "
            "without one); the viewer shows it up to its last complete message",
            file=sys.stderr,
            flush=True,
        )
    elif texts:
        print(f"uavtune: warning: {file}: {' '.join(texts[0].split())[:300]}", file=sys.stderr, flush=True)
    return p


def _free_port(host: str = "127.0.0.1", start: int | None = None, tries: int = 20) -> int:
    """``start`` if free, else the next free one (start None: any free port)."""
    candidates = [0] if start is None else list(range(start, start + tries))
    for port in candidates:
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            try:
                s.bind((host, port))
            except OSError:
                continue
            return s.getsockname()[1]
    raise UserError(f"--port {start}: this port and the next {tries - 1} are in use")


def _csp(grpc_port: int) -> str:
    connect = [
        "'self'",
        f"http://127.0.0.1:{grpc_port}",
        f"http://localhost:{grpc_port}",
        f"ws://127.0.0.1:{grpc_port}",
        "blob:",
        "data:",
    ]
    if analytics_opt_in():
        connect.append("https://tel.rerun.io")
    return (
        "default-src 'self'; "
        "script-src 'self' 'unsafe-inline' 'unsafe-eval' 'wasm-unsafe-eval' blob:; "
        "worker-src 'self' blob:; style-src 'self' 'unsafe-inline'; img-src 'self' data: blob:; "
        # a referenced video (AssetVideo) reaches the viewer's decoder as a data: / blob: URL
        "media-src 'self' data: blob:; font-src 'self' data:; connect-src " + " ".join(connect)
    )


class WebViewer:
    """Rerun's bundled web viewer for one file, on 127.0.0.1, analytics off (module docstring).

    A ``rerun FILE --serve-web`` child (bound to 127.0.0.1, ``CI=1``) hosts the viewer and a gRPC
    server with the recording; a small proxy on ``port`` (0: any free one) serves the viewer's
    files to its own origin only, with a Content-Security-Policy that only lets the page connect
    to this machine."""

    def __init__(self, file: str | os.PathLike, port: int = 9090, startup_timeout: float = 30.0):
        import urllib.request
        from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

        self.file = _check_rrd(file)
        exe = rerun_executable()
        if exe is None:
            raise UserError("the `rerun` viewer is not installed (pip install rerun-sdk)")
        self.port = _free_port(start=port)
        self.grpc_port = _free_port()
        inner = _free_port()
        cmd = [
            exe,
            str(self.file),
            "--serve-web",
            "--bind",
            "127.0.0.1",
            "--web-viewer-port",
            str(inner),
            "--port",
            str(self.grpc_port),
        ]
        self._errlog = tempfile.TemporaryFile()
        # own session: a terminal's Ctrl-C reaches only us, and close() stops the child
        self.proc = subprocess.Popen(
            cmd,
            env=viewer_env(),
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=self._errlog,
            start_new_session=True,
        )
        base = f"http://127.0.0.1:{inner}"
        deadline = time.monotonic() + startup_timeout
        while True:
            if self.proc.poll() is not None:
                self._errlog.seek(0)
                lines = [l for l in self._errlog.read().decode("utf-8", "replace").splitlines() if l.strip()]
                raise UserError(f"rerun viewer exited ({self.proc.returncode}): {lines[-1] if lines else 'no message'}")
            try:
                with urllib.request.urlopen(base + "/", timeout=1.0) as r:
                    if r.status == 200:
                        break
            except OSError:
                pass
            if time.monotonic() > deadline:
                self.close()
                raise UserError(f"rerun viewer did not start within {startup_timeout:.0f} s")
            time.sleep(0.1)

        csp = _csp(self.grpc_port) + "; frame-ancestors 'self'"
        origins = set(default_origins("127.0.0.1", self.port))
        headers = {k: v for k, v in SECURITY_HEADERS.items() if k not in ("Content-Security-Policy", "Cache-Control")}
        hosts = {urllib.parse.urlsplit(o).netloc for o in origins}

        class Handler(BaseHTTPRequestHandler):
            def _refuse(self, status: int, text: str) -> None:
                body = (text + "\n").encode()
                self.send_response(status)
                self.send_header("Content-Type", "text/plain; charset=utf-8")
                self.send_header("Content-Length", str(len(body)))
                for k, v in SECURITY_HEADERS.items():
                    self.send_header(k, v)
                self.end_headers()
                self.wfile.write(body)

            def _not_allowed(self) -> None:
                self._refuse(405, "uavtune view: only GET")

            do_POST = do_PUT = do_DELETE = do_PATCH = do_OPTIONS = _not_allowed  # noqa: N815

            def do_GET(self):  # noqa: N802 - http.server API
                host = (self.headers.get("Host") or "").lower()
                origin = self.headers.get("Origin")
                if host not in hosts:
                    self._refuse(403, f"uavtune view: unknown host {host or '(none)'}")
                    return
                if origin is not None and origin.lower() not in origins:
                    self._refuse(403, f"uavtune view: origin {origin} is not allowed")
                    return
                if self.headers.get("Upgrade"):
                    self._refuse(403, "uavtune view: no WebSocket here")
                    return
                path = clean_path(self.path)
                if path is None:
                    self._refuse(404, "not found")
                    return
                query = urllib.parse.urlsplit(self.path).query
                try:
                    up = urllib.request.urlopen(base + path + (f"?{query}" if query else ""), timeout=30)
                except urllib.error.HTTPError as e:
                    up = e
                except OSError:
                    self.send_error(502, "viewer not reachable")
                    return
                with up:
                    self.send_response(up.status)
                    for k in ("Content-Type", "Content-Length", "Content-Encoding", "Cache-Control"):
                        if up.headers.get(k):
                            self.send_header(k, up.headers[k])
                    for k, v in headers.items():
                        self.send_header(k, v)
                    self.send_header("Content-Security-Policy", csp)
                    self.end_headers()
                    shutil.copyfileobj(up, self.wfile, 1 << 20)

            def log_message(self, *a):  # quiet
                pass

        self.httpd = ThreadingHTTPServer(("127.0.0.1", self.port), Handler)
        self.httpd.daemon_threads = True
        self._thread = threading.Thread(target=self.httpd.serve_forever, name="uavtune-view", daemon=True)
        self._thread.start()
        grpc = f"rerun+http://127.0.0.1:{self.grpc_port}/proxy"
        self.url = f"http://127.0.0.1:{self.port}/?url={urllib.parse.quote(grpc, safe='')}"

    def close(self) -> None:
        httpd = getattr(self, "httpd", None)
        if httpd is not None:
            httpd.shutdown()
            httpd.server_close()
            self.httpd = None
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._errlog.close()

    def __enter__(self) -> WebViewer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _has_display() -> bool:
    if sys.platform.startswith("linux"):
        return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    return True


def view(file: str | os.PathLike, spawn: bool = False, port: int = 9090) -> int:
    """``uavtune view FILE``: serve the web viewer on 127.0.0.1, print its URL, block until
    Ctrl-C. ``spawn``: the native viewer instead (one-line error when it cannot start)."""
    if spawn:
        p = _check_rrd(file)
        exe = rerun_executable()
        if exe is None:
            raise UserError("--spawn: the native Rerun viewer is not installed (pip install rerun-sdk)")
        if not _has_display():
            raise UserError(
                "--spawn: no display for the native viewer (DISPLAY / WAYLAND_DISPLAY unset); "
                "run `uavtune view FILE` for the web viewer"
            )
        proc = subprocess.Popen([exe, str(p)], env=viewer_env(), stdin=subprocess.DEVNULL)
        try:
            rc = proc.wait()
        except KeyboardInterrupt:
            proc.terminate()
            try:
                proc.wait(5)
            except subprocess.TimeoutExpired:
                proc.kill()
            return 0
        if rc != 0:
            raise UserError(f"--spawn: the native viewer exited with code {rc}")
        return 0
    viewer = WebViewer(file, port=port)

    def _stop(signum, frame):  # SIGTERM: stop the Rerun child and free its ports, as for Ctrl-C
        raise KeyboardInterrupt

    try:
        previous = signal.signal(signal.SIGTERM, _stop)
    except ValueError:  # not the main thread (embedded use)
        previous = None
    try:
        print(f"Rerun web viewer for {viewer.file}: {viewer.url}", flush=True)
        print("(local only, analytics off; Ctrl-C to stop)", file=sys.stderr, flush=True)
        while viewer.proc.poll() is None:
            time.sleep(0.5)
        raise UserError(f"rerun viewer exited unexpectedly ({viewer.proc.returncode})")
    except KeyboardInterrupt:
        return 0
    finally:
        viewer.close()
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
