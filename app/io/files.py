"""Small file helpers: a folder written atomically (the generators), a path as OpenCV takes it."""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


def opencv_path(path: str | bytes | os.PathLike) -> str | bytes:
    """``path`` as OpenCV's file functions (``VideoCapture``, ``FileStorage``) take it.

    A file name that is not valid UTF-8 (Python holds its odd bytes as surrogates) makes OpenCV's
    string conversion crash the process (a segmentation fault, not an exception); given as bytes
    the name reaches the file system as it is. Every other name stays a ``str``."""
    s = os.fspath(path)
    if isinstance(s, bytes):
        return s
    try:
        s.encode("utf-8")
    except UnicodeEncodeError:
        return os.fsencode(s)
    return s


@contextmanager
def atomic_dir(out_dir, extra: dict[str, str] | None = None) -> Iterator[Path]:
    """Yield a temporary folder beside ``out_dir``; on success it replaces ``out_dir``.

    ``extra`` text files are added at the end. On any error the temporary folder is removed and
    ``out_dir`` is left as it was (or absent): a failed run leaves nothing half-written."""
    out_dir = Path(out_dir)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", suffix=".tmp", dir=out_dir.parent))
    try:
        tmp.chmod(0o755)  # mkdtemp makes it private
        yield tmp
        for name, text in (extra or {}).items():
            (tmp / name).write_text(text)
        old = None
        if out_dir.exists():
            old = out_dir.with_name(f".{out_dir.name}.old-{os.getpid()}")
            if old.exists():
                shutil.rmtree(old)
            out_dir.rename(old)
        tmp.rename(out_dir)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
