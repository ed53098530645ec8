"""Start-up: :func:`serve` starts the viser server on a loopback port of its own, the gate in
front of it on the public port (:mod:`uavtune.gui.gate`), and prints the URL with the launch
token; :class:`Workbench` holds what the tabs share (the start-up session, the path policy, the
upload folder and its cap) and makes a :class:`~uavtune.gui.tab.Tab` for every browser tab that
connects.

The inputs are checked and the start-up session is built before a server starts, so bad inputs
fail with a message and no server. While the browser loads viser's client, the start-up pipeline
runs once on two frames (warm-up), so the first tab does not pay OpenCV's lazy start. The first
tab that asks for the start-up inputs gets the start-up session; Ctrl-C or SIGTERM stops the
server, closes the tabs and removes the upload folder.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import os
import re
import secrets
import shutil
import signal
import tempfile
import threading
import time
from pathlib import Path

import cv2

import uavtune.pipelines as pipelines
from uavtune.errors import UserError
from uavtune.families import render
from uavtune.gui.paths import PathPolicy
from uavtune.gui.picture import JPEG_QUALITY
from uavtune.gui.state import DEFAULT_ALTITUDE_M, DEFAULT_FOLDER_FPS, Desired
from uavtune.gui.tab import Tab
from uavtune.session import DEFAULT_SAMPLE, Inputs, Session, build_session, folder_needs_fps

DEFAULT_PIPELINE = "groundspeed.corners"  # for a source given without --pipeline (not a sample)


class Workbench:
    """Server-level: the viser server, the start-up session, the path policy, the tabs."""

    def __init__(
        self,
        server,
        inputs: Inputs,
        first: Session,
        policy: PathPolicy,
        upload_dir: Path,
        max_upload: int = 500_000_000,
    ):
        self.server = server
        self.max_upload = max_upload
        self.inputs = inputs
        self._first: Session | None = first
        self.first_key = None
        self.policy = policy
        self.upload_dir = upload_dir
        self.apps: dict[int, Tab] = {}
        self._lock = threading.Lock()
        self.initial = self._initial_state(first)
        server.gui.configure_theme(
            control_layout="fixed",
            control_width="large",
            show_share_button=False,
            show_logo=False,
            brand_color=(40, 110, 200),
        )
        server.gui.set_panel_label("uavtune")
        server.scene.set_up_direction("+z")
        server.on_client_connect(self._connect)
        server.on_client_disconnect(self._disconnect)

    def _initial_state(self, s: Session) -> Desired:
        inp = s.inputs
        src = inp.source or f"sample:{DEFAULT_SAMPLE}"
        alt = s.altitude
        if alt is None and s.telemetry is not None:
            try:
                alt = s.telemetry.at(0.0).altitude_m
            except Exception:
                alt = None
        given = self.inputs
        d = Desired(
            source=src,
            pipeline=s.pipeline_name,
            camera=inp.camera,
            telemetry=inp.telemetry,
            use_telemetry=s.telemetry is not None and s.altitude is None,
            telemetry_offset=float(s.telemetry.offset_s) if s.telemetry is not None else 0.0,
            altitude=float(alt or DEFAULT_ALTITUDE_M),
            altitude_given=given.altitude is not None,
            fps=inp.fps,
            fps_given=given.fps is not None,
            params=dict(s.params),
            params_b=dict(s.params),
            frame=1 if len(s.source) > 1 else 0,
        )
        self.first_key = d.inputs_key()
        return d

    def take_first_session(self, key: tuple) -> Session | None:
        """The start-up session goes to the first tab that asks for the same inputs."""
        with self._lock:
            if self._first is not None and key == self.first_key:
                s, self._first = self._first, None
                return s
        return None

    def _connect(self, client) -> None:
        app = Tab(self, client)
        with self._lock:
            self.apps[client.client_id] = app
        app.start()

    def _disconnect(self, client) -> None:
        with self._lock:
            app = self.apps.pop(client.client_id, None)
        if app is not None:
            app.close()

    def close(self) -> None:
        with self._lock:
            apps = list(self.apps.values())
            self.apps.clear()
            first, self._first = self._first, None
        for a in apps:
            a.close(wait=True)
        if first is not None:
            first.source.close()


def open_first(inputs: Inputs) -> Session:
    """The start-up session. What the GUI asks for itself may be left out: an image folder that
    names no frame rate opens at DEFAULT_FOLDER_FPS, a source without a height above ground at
    DEFAULT_ALTITUDE_M (each with a note and a field in the GUI); the command-line options
    remain shortcuts. Any other problem is the error it is."""
    if inputs.fps is None and inputs.source and folder_needs_fps(inputs.source):
        inputs = dataclasses.replace(inputs, fps=DEFAULT_FOLDER_FPS)
    try:
        return build_session(inputs)
    except UserError as first_error:
        if inputs.altitude is not None:
            raise
        try:
            return build_session(dataclasses.replace(inputs, altitude=DEFAULT_ALTITUDE_M))
        except UserError:
            raise first_error from None


def refuse_share_tunnel(server) -> None:
    """viser keeps a handler that opens a public share tunnel for any client; the gate drops the
    request, and this refuses it a second time should one reach the server by another way."""

    def refuse(*args, **kwargs):
        print("uavtune: refused a share-URL request at the server (the workbench is never tunnelled)", flush=True)
        return None

    server.request_share_url = refuse


def _warm_up(sess: Session) -> None:
    """Run the start-up pipeline once on frames 0-1 while the browser loads viser's client, so the
    first tab does not pay OpenCV's lazy initialisation (thread pools, JPEG codec). Uses its own
    source: a Source is not shared between threads."""
    try:
        s = build_session(dataclasses.replace(sess.inputs))
        try:
            pipe = s.make_pipeline()
            for i in range(min(2, len(s.source))):
                res = pipe.step(s.read(i))
                img = render(s.pipeline_name, s.read(i).image, res, "overlay")
            cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
        finally:
            s.source.close()
    except Exception:
        pass


#: the default cap on one upload (a few minutes of 1080p flight video)
DEFAULT_MAX_UPLOAD_MB = 500.0
_TOKEN_OK = re.compile(r"[A-Za-z0-9._~-]{8,200}")


def check_security_options(host: str, token: str | None, no_token: bool, allow_origin, max_upload_mb: float) -> None:
    """The access options are consistent (a one-line UserError otherwise)."""
    from uavtune.access import is_loopback, normalize_origin

    if token is not None and no_token:
        raise UserError("--token and --no-token: give one of them")
    if token is not None and not _TOKEN_OK.fullmatch(token):
        raise UserError(f"--token {token}: expected 8 to 200 letters, digits or . _ ~ -")
    if no_token and not is_loopback(host):
        raise UserError(f"--no-token: allowed only on a loopback address (127.0.0.1, localhost), not --host {host}")
    for o in allow_origin:
        try:
            normalize_origin(o)
        except ValueError as e:
            raise UserError(f"--allow-origin {e}") from None
    if not max_upload_mb > 0:
        raise UserError(f"--max-upload-mb {max_upload_mb:g}: expected a size in MB > 0")


def serve(
    inputs: Inputs,
    host: str = "127.0.0.1",
    port: int = 8080,
    allow: list[str] | tuple = (),
    *,
    token: str | None = None,
    no_token: bool = False,
    allow_origin: list[str] | tuple = (),
    max_upload_mb: float = DEFAULT_MAX_UPLOAD_MB,
) -> int:
    """Start the workbench and block until Ctrl-C. Returns the exit code (0)."""
    check_security_options(host, token, no_token, allow_origin, max_upload_mb)
    for a in allow:
        if not Path(a).is_dir():
            raise UserError(f"--allow {a}: no such folder")
    if inputs.fps is not None and not inputs.fps > 0:
        raise UserError(f"--fps {inputs.fps}: expected a frame rate > 0")
    if inputs.pipeline is None and not inputs.preset and not (inputs.source or "sample:").startswith("sample:"):
        # a plain video without --pipeline: open it with the default pipeline (switchable in the GUI)
        inputs = dataclasses.replace(
            inputs,
            pipeline=DEFAULT_PIPELINE if DEFAULT_PIPELINE in pipelines.REGISTRY else sorted(pipelines.REGISTRY)[0],
        )
    first = open_first(inputs)  # bad inputs fail here, before a server starts
    threading.Thread(target=_warm_up, args=(first,), daemon=True).start()
    import viser

    from uavtune.access import is_loopback
    from uavtune.gui.gate import Gate, inner_guard, probe_inner
    from uavtune.resources import bundled_samples_dir

    upload_dir = Path(tempfile.mkdtemp(prefix="uavtune-uploads-"))
    policy = PathPolicy(list(allow) + [bundled_samples_dir(), os.getcwd(), upload_dir])
    # viser on a loopback port of its own, answering only the gate; the gate on the public port
    # checks every request first (uavtune.gui.gate)
    secret = secrets.token_urlsafe(32)
    with inner_guard(secret), contextlib.redirect_stdout(io.StringIO()):  # viser's banner names its own port
        server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    refuse_share_tunnel(server)
    if not no_token and token is None:
        token = secrets.token_urlsafe(24)
    gate = Gate(
        host,
        port,
        server.get_port(),
        secret=secret,
        token=None if no_token else token,
        origins=allow_origin,
        max_upload=int(max_upload_mb * 1e6),
    )
    try:
        status = probe_inner(server.get_port())
        if status != 403:
            raise RuntimeError(
                f"viser's own port answered a request without the gate's key ({status}, expected 403): "
                "this viser version does not take the access check, so the workbench does not start"
            )
        gate.start()
    except OSError as e:
        server.stop()
        shutil.rmtree(upload_dir, ignore_errors=True)
        raise UserError(str(e)) from None
    except BaseException:
        server.stop()
        shutil.rmtree(upload_dir, ignore_errors=True)
        raise
    bench = Workbench(server, inputs, first, policy, upload_dir, max_upload=int(max_upload_mb * 1e6))
    shown_host = "127.0.0.1" if host in ("0.0.0.0", "::", "") else host
    shown = f"[{shown_host}]" if ":" in shown_host else shown_host
    url = f"http://{shown}:{gate.port}/" + ("" if no_token else f"?token={token}")
    print(f"uavtune: {first.pipeline_name} on {inputs.source or 'sample:' + DEFAULT_SAMPLE} — open {url}", flush=True)
    if no_token:
        print("uavtune: no launch token (--no-token): any program of any user on this machine can connect", flush=True)
    if not is_loopback(host):
        print(
            f"uavtune: warning: listening on {host}, reachable from the network; anyone with the token can "
            f"drive this workbench and open files under its folders"
            + (
                f" (from another machine: --allow-origin http://ADDRESS:{gate.port})"
                if host in ("0.0.0.0", "::", "")
                else ""
            ),
            flush=True,
        )

    def _stop(signum, frame):  # SIGTERM: clean up as for Ctrl-C
        raise KeyboardInterrupt

    try:
        signal.signal(signal.SIGTERM, _stop)
    except ValueError:  # not the main thread (embedded use)
        pass
    try:
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        pass
    finally:
        bench.close()
        gate.stop()
        try:
            server.stop()
        except Exception:
            pass
        shutil.rmtree(upload_dir, ignore_errors=True)
    return 0
