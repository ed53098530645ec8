"""Process a whole source: the frame loop shared by ``uavtune run`` and ``uavtune batch``.

:func:`process` steps the session's pipeline over every frame, writes the family's CSV rows to a
temporary file beside the target (renamed into place only when the whole source went through,
removed otherwise, so an interrupted run never leaves a truncated CSV), feeds an optional
recorder, and returns what a summary needs: counts and, per frame, the family's plotted value
beside the truth column it compares with.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from uavtune.errors import UserError, forget_temp, temp_beside
from uavtune.families import family_for


@dataclass
class RunStats:
    frames: int = 0  # frames processed (decoded)
    estimates: int = 0  # frames whose result is ``ok``
    skipped: int = 0  # frames the source could not decode (skipped and counted)
    missing_at_end: int = 0  # frames a video's container declares past its decodable end (a cut file)
    label: str = ""  # what ``values`` are (the family's plotted quantity, e.g. "speed (m/s)")
    values: dict[int, float | None] = field(default_factory=dict)  # frame -> the family's plotted value

    @property
    def coverage(self) -> float:
        return self.estimates / self.frames if self.frames else 0.0


def process(
    sess,
    *,
    csv_path: Path | None = None,
    recorder: Any = None,
    on_frame: Callable[[], None] | None = None,
    on_result: Callable[[Any, Any], None] | None = None,
    extra_columns: tuple[str, ...] = (),
    extra_cells: Callable[[Any], list[str]] | None = None,
    prefetch: int = 4,
) -> RunStats:
    """Run ``sess``'s pipeline over its whole source (see the module docstring). Closes the
    source and the recorder (``close(ok)``) in every case; ``frames`` is 0 when none decoded.
    ``on_result(frame, result)`` sees every result; ``extra_columns`` and ``extra_cells(frame)`` add
    cells after the family's own on every CSV row (the flight log's truth). ``prefetch`` frames are
    decoded ahead on a reader thread (:meth:`uavtune.session.Session.frames`); 0 decodes inline, for
    a caller whose processes already fill the cores."""
    family = family_for(sess.pipeline_name)
    stats = RunStats()
    tmp = out = None
    ok = False
    try:
        if csv_path is not None and family.csv_columns is None:
            raise UserError(f"--csv: pipeline {sess.pipeline_name} has no CSV columns (no result family covers it)")
        pipe = sess.make_pipeline()
        if csv_path is not None:
            fd, tmp = temp_beside(csv_path)
            out = os.fdopen(fd, "w", newline="")
            out.write(",".join(tuple(family.csv_columns) + tuple(extra_columns)) + "\n")
        for frame in sess.frames(prefetch):
            res = pipe.step(frame)
            stats.frames += 1
            if getattr(res, "ok", False):
                stats.estimates += 1
            stats.label, stats.values[frame.index] = family.primary(res)
            if on_result is not None:
                on_result(frame, res)
            if out is not None:
                extra = extra_cells(frame) if extra_cells is not None else []
                try:
                    for r in family.csv_rows(res):
                        out.write(",".join(r + extra) + "\n")
                except OSError as e:
                    raise UserError(
                        f"--csv {csv_path}: cannot be written ({e.strerror or e}); nothing was changed"
                    ) from None
            if recorder is not None:
                recorder.log(frame, res)
            if on_frame is not None:
                on_frame()
        ok = True
    finally:
        try:
            if out is not None:
                try:
                    out.close()  # the last buffered rows: a full disk shows here
                except OSError as e:
                    if ok:
                        ok = False
                        raise UserError(
                            f"--csv {csv_path}: cannot be written ({e.strerror or e}); nothing was changed"
                        ) from None
                if ok:
                    umask = os.umask(0)
                    os.umask(umask)  # mkstemp makes 0600; a CSV is 0666 & ~umask
                    os.chmod(tmp, 0o666 & ~umask)
                    os.replace(tmp, csv_path)
                    forget_temp(tmp)
                    tmp = None
        finally:
            if tmp is not None:
                forget_temp(tmp, remove=True)
            try:
                if recorder is not None:
                    recorder.close(ok)
            finally:
                sess.source.close()
    stats.skipped = getattr(sess.source, "skipped", 0)
    stats.missing_at_end = getattr(sess.source, "missing_at_end", 0)
    return stats


def quiet_opencv() -> None:
    """OpenCV's own warnings off (errors stay), unless ``OPENCV_LOG_LEVEL`` says otherwise: they
    repeat what uavtune's one-line errors say, in OpenCV's words ("VIDEOIO(FFMPEG): backend is
    generally available but can't be used to capture by name" for a file that is no video).
    FFmpeg's messages are not OpenCV's and are not touched here: what it says about a file that
    cannot be opened goes into the one-line error (uavtune.io.sources), what it says while
    ``uavtune run`` decodes a damaged video into one warning (uavtune.io.ffmpeg_log)."""
    if "OPENCV_LOG_LEVEL" in os.environ:
        return
    import cv2

    cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_ERROR)
