"""What compiled code (FFmpeg inside OpenCV) writes to the process's stderr, taken off the terminal.

FFmpeg logs straight to file descriptor 2, a line per damaged packet: a video with a few broken
seconds prints hundreds of ``[h264 @ 0x...] error while decoding MB 29 16`` lines around
uavtune's own summary. Two helpers take them in hand:

- :func:`captured_stderr`: the lines written meanwhile, into a list (opening a file: what FFmpeg
  says about a file that cannot be opened becomes part of the one-line error).
- :func:`ffmpeg_summarised`: for a whole run, FFmpeg's lines are counted and said in one line
  at the end (how many, the first of them); Python's own messages (the progress bar, warnings)
  still reach the terminal as they are written, and any other compiled code's lines are shown
  at the end as they were. Frames FFmpeg conceals (decodes despite a damaged packet, with smeared
  blocks) are processed like the others: the summary line is what says they may be damaged.

Decision: FFmpeg's own log is the file's fault, not the user's: one line that names the file and
the count serves better than a screen of packet numbers. ``OPENCV_FFMPEG_LOGLEVEL`` or
``OPENCV_FFMPEG_DEBUG`` set in the environment (OpenCV's own switches) leave FFmpeg's log
untouched, for whoever wants it whole.
"""

from __future__ import annotations

import contextlib
import io
import os
import re
import sys
import tempfile
from collections.abc import Iterator

#: FFmpeg's log prefix: ``[h264 @ 0x55d0c1a2b3c0] `` (component and context address)
_FFMPEG_PREFIX = re.compile(r"^\[[^\]]* @ 0x[0-9a-f]+\] ")
#: at most this much of a run's captured output is read back (a long, badly damaged video)
_READ_BACK_BYTES = 8 << 20
#: at most this many lines of other compiled code are shown again
_OTHER_LINES = 50


@contextlib.contextmanager
def _fd2_to(tmp) -> Iterator[None]:
    """File descriptor 2 pointed at ``tmp`` meanwhile, or left as it is when there is no
    descriptor 2 to redirect. Python's ``sys.stderr``, when it writes to descriptor 2,
    is pointed at the terminal meanwhile, so the messages it writes keep their place."""
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError, AttributeError):
        yield
        return
    try:
        on_fd2 = sys.stderr.fileno() == 2
    except (AttributeError, ValueError, io.UnsupportedOperation):  # pytest's capture, a StringIO
        on_fd2 = False
    old, term = sys.stderr, None
    if on_fd2:
        enc = getattr(old, "encoding", None) or "utf-8"
        term = os.fdopen(os.dup(saved), "w", buffering=1, encoding=enc, errors="backslashreplace")
        sys.stderr = term
    os.dup2(tmp.fileno(), 2)
    try:
        yield
    finally:
        if term is not None:
            term.flush()
            sys.stderr = old
            term.close()
        os.dup2(saved, 2)
        os.close(saved)


def _lines(tmp) -> list[str]:
    tmp.seek(0)
    return tmp.read(_READ_BACK_BYTES).decode("utf-8", "replace").splitlines()


@contextlib.contextmanager
def captured_stderr(out: list[str], raw: list[str] | None = None) -> Iterator[None]:
    """What compiled code writes to the process's stderr meanwhile, as lines into ``out`` instead
    of the terminal (FFmpeg's ``[demuxer @ 0x...]`` prefix taken off, blank lines dropped); into
    ``raw`` as they were written."""
    with tempfile.TemporaryFile() as tmp:
        try:
            with _fd2_to(tmp):
                yield
        finally:
            lines = [ln for ln in _lines(tmp) if ln.strip()]
            out.extend(_FFMPEG_PREFIX.sub("", ln).strip() for ln in lines)
            if raw is not None:
                raw.extend(lines)


def write_back(lines: list[str]) -> None:
    """``lines`` written to the process's stderr descriptor, where compiled code writes (so a run's
    :func:`ffmpeg_summarised` counts them like the rest of FFmpeg's)."""
    if lines:
        sys.stderr.flush()
        os.write(2, ("\n".join(lines) + "\n").encode("utf-8", "replace"))


def ffmpeg_left_alone() -> bool:
    """Whether the user asked for FFmpeg's own log (OpenCV's switches in the environment)."""
    return "OPENCV_FFMPEG_LOGLEVEL" in os.environ or "OPENCV_FFMPEG_DEBUG" in os.environ


def summary(lines: list[str], where: str) -> tuple[str | None, list[str]]:
    """FFmpeg's lines among ``lines`` said in one line about ``where`` (None when there are none),
    and the other non-blank lines as they were."""
    ff = [ln for ln in lines if _FFMPEG_PREFIX.match(ln)]
    other = [ln for ln in lines if ln.strip() and not _FFMPEG_PREFIX.match(ln)]
    if not ff:
        return None, other
    first = _FFMPEG_PREFIX.sub("", ff[0]).strip().rstrip(".")
    return (
        f"{where}: FFmpeg reported {len(ff)} problem(s) while decoding it (first: {first}): frames it "
        "could not decode are skipped, frames it concealed may show damaged blocks"
    ), other


@contextlib.contextmanager
def ffmpeg_summarised(where: str, say=None) -> Iterator[None]:
    """For a whole run over ``where`` (a source's name): FFmpeg's lines kept off the terminal and
    said at the end in one line through ``say`` (default: a ``uavtune: warning:`` line on stderr);
    other compiled code's lines shown at the end as they were. Does nothing when
    :func:`ffmpeg_left_alone`."""
    if ffmpeg_left_alone():
        yield
        return
    with tempfile.TemporaryFile() as tmp:
        try:
            with _fd2_to(tmp):
                yield
        finally:
            line, other = summary(_lines(tmp), where)
            for ln in other[:_OTHER_LINES]:
                print(ln, file=sys.stderr)
            if len(other) > _OTHER_LINES:
                print(f"({len(other) - _OTHER_LINES} more lines)", file=sys.stderr)
            if line is not None:
                (say or (lambda s: print(f"uavtune: warning: {s}", file=sys.stderr)))(line)
