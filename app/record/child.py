"""A recording in a short-lived child process, for a long-running server (the GUI's "Record to
Rerun").

Why a process: rerun-sdk keeps every ``RecordingStream`` made from Python alive until the SDK
shuts down (its lifetime is managed by the Rust side, so that no ``Drop`` runs at an arbitrary
point of Python's garbage collection); ``disconnect()`` closes the file but the stream's batcher
and worker threads stay. Measured with rerun-sdk 0.46: four native threads more in the process
after each recording (two per stream: the recording's and its blueprint's), for the life of the
server. A child process started fresh (``spawn``: no thread of the server is copied into it)
takes them with it when it exits, so the server's thread count stays constant however many
recordings are made.

Everything the child needs travels as plain values (the :class:`~uavtune.session.Inputs`, the
parameters, the recorder's options); it opens its own session and decoder. It reports progress,
then the summary or the one-line error, through a pipe. On SIGINT, SIGTERM or SIGHUP it removes
its temporary file and exits; the server removes the whole upload folder when it stops.
"""

from __future__ import annotations

import multiprocessing
import os
import sys
import time
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any

from uavtune.errors import UserError

#: at most this many progress messages per second from the child
PROGRESS_HZ = 4.0


def _child(inputs, out: str, params: dict[str, Any], options: dict[str, Any], conn) -> None:
    from uavtune.errors import Interrupted, install_signal_handlers, remove_live_temps

    os.environ.setdefault("RUST_LOG", "off")
    install_signal_handlers()
    try:
        from uavtune.io.limits import set_opencv_limit
        from uavtune.process import quiet_opencv
        from uavtune.record.recorder import record_session
        from uavtune.session import build_session

        set_opencv_limit()
        quiet_opencv()
        sess = build_session(inputs)
        last = [0.0]

        def progress(done: int, total: int) -> None:
            now = time.monotonic()
            if now - last[0] >= 1.0 / PROGRESS_HZ or done >= total:
                last[0] = now
                conn.send(("progress", done, total))

        try:
            s = record_session(sess, out, params=params, progress=progress, **options)
        finally:
            sess.source.close()
        if s.path is None:
            conn.send(("error", f"{out}: the recording was not finished"))
        else:
            conn.send(("done", str(s.path), s.frames, s.estimates))
    except UserError as e:
        conn.send(("error", str(e)))
    except (Interrupted, KeyboardInterrupt):
        remove_live_temps()
    except Exception as e:  # a bug: its traceback goes to the server's terminal
        conn.send(("bug", f"{type(e).__name__}: {e}", traceback.format_exc()))
    finally:
        remove_live_temps()
        conn.close()


class ChildRecording:
    """What :func:`record_in_child` returns: the file written, frames and estimates."""

    def __init__(self, path: Path, frames: int, estimates: int):
        self.path, self.frames, self.estimates = path, frames, estimates


def record_in_child(
    inputs,
    out: str | os.PathLike,
    *,
    params: dict[str, Any],
    progress: Callable[[int, int], Any] | None = None,
    **options,
) -> ChildRecording:
    """Record ``inputs`` to ``out`` in a child process and wait for it (call from a thread of its
    own). UserError with the child's one-line message when the recording cannot be made."""
    ctx = multiprocessing.get_context("spawn")
    recv, send = ctx.Pipe(duplex=False)
    proc = ctx.Process(
        target=_child, args=(inputs, os.fspath(out), dict(params), dict(options), send), name="uavtune-record"
    )
    proc.daemon = True  # never outlives the server
    proc.start()
    send.close()
    result = None
    try:
        while True:
            try:
                if not recv.poll(0.5):
                    if not proc.is_alive():
                        break
                    continue
                msg = recv.recv()
            except (EOFError, OSError):
                break
            if msg[0] == "progress":
                if progress is not None:
                    progress(msg[1], msg[2])
            else:
                result = msg
    finally:
        recv.close()
        proc.join(30)
        if proc.is_alive():
            proc.kill()
            proc.join()
    if result is None:
        raise UserError(f"the recording process ended without a result (exit code {proc.exitcode})")
    if result[0] == "error":
        raise UserError(result[1])
    if result[0] == "bug":
        print(result[2], file=sys.stderr, end="")
        raise RuntimeError(result[1])
    return ChildRecording(Path(result[1]), int(result[2]), int(result[3]))
