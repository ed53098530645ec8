"""The one exception type for bad input (the CLI prints its message and exits 2), and the one
output policy every writer follows: :func:`check_output_path` before anything is computed,
:func:`temp_beside` for the temporary file the output is written through (removed on every error
and, via :func:`install_signal_handlers`, on SIGINT, SIGTERM and SIGHUP)."""

from __future__ import annotations

import os
import signal
import stat
import tempfile
from pathlib import Path


class UserError(Exception):
    """Bad input: one line naming the file, key or value and what was expected."""


def check_output_path(path, flag: str) -> Path:
    """UserError (one line) unless a file can be written at ``path``; called before any processing.

    Only a regular file (or a new name) is an output: a device, a FIFO, a socket or a folder is
    refused, since the atomic write would replace it with a file. A symbolic link is followed:
    the file it points to is written, and the link stays. A name the file system refuses (too
    long, a read-only or virtual file system such as /proc) is refused here too, by creating and
    removing the temporary file the write would use. An empty name is refused (it names no file)."""
    if not os.fspath(path).strip():
        raise UserError(f"{flag} {os.fspath(path)!r}: empty, expected the name of a file to write")
    p = Path(path)
    n = len(os.fsencode(p.name))
    if n > 255:
        raise UserError(f"{flag} {path}: the file name is {n} bytes, over the file system's limit of 255")
    try:
        if p.is_symlink():
            p = Path(os.path.realpath(p))
    except OSError as e:
        raise UserError(f"{flag} {path}: cannot be written ({e.strerror or e})") from None
    parent = p.parent if str(p.parent) else Path(".")
    try:
        p.stat()
    except FileNotFoundError:
        pass
    except OSError as e:
        raise UserError(f"{flag} {path}: cannot be written ({e.strerror or e})") from None
    if p.is_dir():
        raise UserError(f"{flag} {path}: is a folder, expected a file name")
    if p.exists():
        mode = p.stat().st_mode
        if not stat.S_ISREG(mode):
            kind = file_kind(mode) or "not a regular file"
            raise UserError(f"{flag} {path}: is {kind}, expected a regular file to write")
    if not parent.is_dir():
        raise UserError(f"{flag} {path}: folder {parent} does not exist")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise UserError(f"{flag} {path}: no permission to write in {parent}")
    if p.exists() and not os.access(p, os.W_OK):
        raise UserError(f"{flag} {path}: the file exists and is read-only")
    try:
        fd, tmp = temp_beside(p)
        os.close(fd)
        forget_temp(tmp, remove=True)
    except OSError as e:
        raise UserError(f"{flag} {path}: cannot write in {parent} ({e.strerror or e})") from None
    return p


def check_output_folder(path, flag: str, what: str) -> Path:
    """UserError (one line) unless ``path`` names a folder or a new name: an empty name, a file, a
    device or another non-folder is refused. ``what`` says what the folder is for ("the samples",
    "the batch's outputs"). Nothing is made here (:func:`make_output_folder` makes it)."""
    text = os.fspath(path)
    if not text.strip():
        raise UserError(f"{flag} {text!r}: empty, expected a folder to write {what} into")
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        return Path(path)
    except OSError as e:
        raise UserError(f"{flag} {text}: cannot be used as the output folder ({e.strerror or e})") from None
    if not stat.S_ISDIR(mode):
        raise UserError(f"{flag} {text}: is {file_kind(mode) or 'a file'}, expected a folder to write {what} into")
    return Path(path)


def make_output_folder(path, flag: str, what: str) -> Path:
    """The folder ``path`` (:func:`check_output_folder`), made when it is missing (with its
    parents); UserError (one line) when it cannot be made or nothing can be written in it."""
    p = check_output_folder(path, flag, what)
    text = os.fspath(path)
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UserError(f"{flag} {text}: cannot create the output folder ({e.strerror or e})") from None
    try:
        fd, tmp = temp_beside(p / "uavtune-check")
        os.close(fd)
        forget_temp(tmp, remove=True)
    except OSError as e:
        raise UserError(f"{flag} {text}: cannot write in the output folder ({e.strerror or e})") from None
    return p


def file_kind(mode: int) -> str | None:
    """What a file that is neither a regular file nor a folder is, in words (None for those two)."""
    if stat.S_ISFIFO(mode):
        return "a FIFO (named pipe)"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    if not (stat.S_ISREG(mode) or stat.S_ISDIR(mode)):
        return "not a regular file"
    return None


def check_input_file(path, what: str = "", *, folder_ok: bool = False) -> None:
    """UserError for an input that is a FIFO, a socket or a device (opening one could block
    forever or read without end), or a folder unless ``folder_ok``. Checked with stat, before any
    open; a missing file is left to the reader's own message."""
    try:
        mode = os.stat(path).st_mode
    except (OSError, ValueError):
        return
    label = f"{what} {path}" if what else f"{path}"
    kind = file_kind(mode)
    if kind is not None:
        raise UserError(f"{label}: is {kind}, expected a regular file")
    if stat.S_ISDIR(mode) and not folder_ok:
        raise UserError(f"{label}: is a folder, expected a file")


# -- temporary files -----------------------------------------------------------------------------
_LIVE_TEMPS: set[str] = set()


def temp_beside(target, suffix: str = ".tmp") -> tuple[int, str]:
    """``(fd, path)`` of a new hidden temporary file in ``target``'s folder, named after it (cut
    short so the name stays within the file system's limit). It is registered: remove it with
    :func:`forget_temp` after renaming it into place or on error; a signal removes it too."""
    target = Path(target)
    stem = os.fsencode(target.name)[:160].decode("utf-8", "ignore")
    fd, tmp = tempfile.mkstemp(prefix=f".{stem}.", suffix=suffix, dir=target.parent if str(target.parent) else ".")
    _LIVE_TEMPS.add(tmp)
    return fd, tmp


def forget_temp(tmp, remove: bool = False) -> None:
    """``tmp`` is no longer a stray: renamed into place, or (``remove``) deleted now."""
    tmp = os.fspath(tmp)
    _LIVE_TEMPS.discard(tmp)
    if remove:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass


def remove_live_temps() -> None:
    for tmp in list(_LIVE_TEMPS):
        forget_temp(tmp, remove=True)


class Interrupted(BaseException):
    """A termination signal, raised in the main thread so every ``finally`` cleans up."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum

    @property
    def exit_code(self) -> int:
        return 128 + self.signum

    @property
    def name(self) -> str:
        return signal.Signals(self.signum).name


def _raise_interrupted(signum, frame) -> None:
    raise Interrupted(signum)


def install_signal_handlers() -> dict:
    """SIGTERM and SIGHUP raise :class:`Interrupted` (SIGINT raises KeyboardInterrupt as always),
    so outputs being written are removed, not left half-written. Returns the previous handlers
    (for :func:`restore_signal_handlers`)."""
    old = {}
    for sig in (signal.SIGTERM, getattr(signal, "SIGHUP", None)):
        if sig is not None:
            try:
                old[sig] = signal.signal(sig, _raise_interrupted)
            except (ValueError, OSError):  # not the main thread
                pass
    return old


def restore_signal_handlers(old: dict) -> None:
    for sig, handler in old.items():
        signal.signal(sig, handler)


def check_outputs_apart(
    outputs: dict[str, Path | None], inputs: dict[str, str | None], made: dict[str, str | None] | None = None
) -> None:
    """UserError when two outputs are one file, or an output is one of the run's inputs (the same
    file, however it is spelled: compared by device and inode). ``made``: files the run reads and
    writes that may not exist yet (the study of ``tune``), kept apart from both."""

    def key(path) -> tuple[int, int] | str:
        try:
            st = os.stat(path)
            return (st.st_dev, st.st_ino)
        except OSError:
            return os.path.realpath(path)

    seen: dict = {}
    for what, path in inputs.items():
        if path and not str(path).startswith("sample:") and os.path.exists(path):
            seen.setdefault(key(path), f"the {what}")
    for what, path in (made or {}).items():
        if path:
            k = key(path)
            if k in seen:
                raise UserError(f"the {what} {path}: is {seen[k]} of this run; choose another file name")
            seen[k] = f"the {what}"
    for flag, path in outputs.items():
        if path is None:
            continue
        k = key(path)
        if k in seen:
            raise UserError(f"{flag} {path}: is {seen[k]} of this run; choose another file name")
        seen[k] = f"the output of {flag}"
