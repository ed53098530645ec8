"""The files the browser may open (:class:`PathPolicy`), :func:`preset_name`, the check of a
preset's name typed in the browser, and :func:`safe_name`, a file name without folders or odd
characters for uploads."""

from __future__ import annotations

import os
import re
import stat
from collections.abc import Iterable
from pathlib import Path

from uavtune.errors import UserError, file_kind

#: names Windows reserves for devices (refused as preset names everywhere, so presets travel)
RESERVED_NAMES = frozenset(
    ["con", "prn", "aux", "nul"] + [f"com{i}" for i in range(1, 10)] + [f"lpt{i}" for i in range(1, 10)]
)
#: the longest preset name (without ``.json``)
MAX_NAME = 100
#: the longest path and file name Linux opens (PATH_MAX, NAME_MAX), in bytes
MAX_PATH_BYTES = 4096
MAX_NAME_BYTES = 255
#: a path in a message is cut to about this many characters
SHOWN_CHARS = 80


def shown(text: str) -> str:
    """``text`` for a message: control characters escaped, a long one cut in the middle."""
    t = text.encode("unicode_escape").decode("ascii") if not text.isprintable() else text
    if len(t) > SHOWN_CHARS:
        t = f"{t[:50]}...{t[-20:]} ({len(text)} characters)"
    return t


class PathPolicy:
    """Paths typed in the browser are opened only under the allowed folders.

    Allowed: the folders given with ``--allow``, the bundled samples, the current directory at
    start-up, and the GUI's own upload folder. A path is resolved (symlinks followed, ``..``
    removed) before the check, so neither a symlink nor ``../`` leaves the allowed folders.
    Relative paths are taken relative to the current directory. Only regular files are opened
    (and folders where a folder is asked for): a FIFO, a device or a socket is refused, since
    reading one can block the server or read what is not a file."""

    def __init__(self, roots: Iterable[str | os.PathLike], cwd: str | os.PathLike | None = None):
        self.cwd = Path(cwd or os.getcwd()).resolve()
        self.roots: list[Path] = []
        for r in roots:
            self.add(r)

    def add(self, root: str | os.PathLike) -> None:
        p = Path(root)
        if not p.is_absolute():
            p = self.cwd / p
        p = p.resolve()
        if p not in self.roots:
            self.roots.append(p)

    def check(self, path: str, *, what: str = "file", folder_ok: bool = False, field: str = "") -> Path:
        """The resolved path, or a UserError naming the ``field`` it was typed in, the path (cut
        short when long) and what was expected. ``folder_ok``: a folder is accepted too (an image
        folder as a source)."""
        try:
            return self._check(path, what, folder_ok)
        except UserError as e:
            raise UserError(f"{field}: {e}" if field else str(e)) from None

    def _check(self, path: str, what: str, folder_ok: bool) -> Path:
        raw = (path or "").strip()
        if not raw:
            raise UserError(f"no {what} path given")
        text = shown(raw)
        if "\0" in raw:
            raise UserError(f"{text}: a path cannot hold a NUL character (expected a {what} path)")
        n = len(os.fsencode(raw))
        longest = max(len(os.fsencode(part)) for part in raw.split("/"))
        if n > MAX_PATH_BYTES or longest > MAX_NAME_BYTES:
            raise UserError(
                f"{text}: too long, expected a {what} path of at most {MAX_PATH_BYTES} bytes "
                f"with names of at most {MAX_NAME_BYTES}"
            )
        p = Path(os.path.expanduser(raw))
        if not p.is_absolute():
            p = self.cwd / p
        try:
            rp = p.resolve()
        except (OSError, RuntimeError) as e:  # a symlink loop
            raise UserError(f"{text}: cannot be resolved ({e})") from None
        if not self._inside(rp):
            allowed = ", ".join(str(r) for r in self.roots)
            raise UserError(
                f"{text}: outside the folders this server may open ({allowed}); restart with --allow DIR to add one"
            )
        try:
            mode = rp.stat().st_mode
        except FileNotFoundError:
            raise UserError(f"{text}: no such {what}") from None
        except OSError as e:
            raise UserError(f"{text}: cannot be read ({e.strerror or e})") from None
        odd = file_kind(mode)
        if odd is not None:
            raise UserError(f"{text}: is {odd}, expected a {what}")
        if stat.S_ISDIR(mode) and not folder_ok:
            raise UserError(f"{text}: is a folder, expected a {what}")
        if stat.S_ISDIR(mode):
            self._check_links(text, rp)
        return rp

    def _inside(self, p: Path) -> bool:
        return any(p == r or p.is_relative_to(r) for r in self.roots)

    def _check_links(self, text: str, folder: Path) -> None:  # text: as shown in messages
        """A folder is read file by file (an image folder): none of its entries may be a link that
        leads out of the allowed folders."""
        try:
            entries = list(os.scandir(folder))
        except OSError as e:
            raise UserError(f"{text}: cannot list the folder ({e.strerror or e})") from None
        for e in entries:
            if e.is_symlink():
                try:
                    target = Path(e.path).resolve()
                except (OSError, RuntimeError):
                    continue  # a loop: the folder source skips what is not a file
                if not self._inside(target):
                    raise UserError(f"{text}: {e.name} links outside the folders this server may open")


_SAFE = re.compile(r"[^A-Za-z0-9._-]+")
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")


def preset_name(name: str, suffix: str = ".json") -> str:
    """The file name of a preset called ``name`` (``suffix`` added when missing), or a UserError:
    a plain file name is expected (letters, digits, ``. _ -``, starting with a letter or digit, at
    most 100 characters, not a name Windows reserves for a device)."""
    text = (name or "").strip()
    if not text:
        raise UserError("preset name: empty, expected a file name such as my-preset")
    if "/" in text or "\\" in text or os.path.isabs(text):
        raise UserError(f"preset name {text}: a plain file name is expected, without folders")
    stem = text[: -len(suffix)] if suffix and text.lower().endswith(suffix) else text
    if len(stem) > MAX_NAME:
        raise UserError(f"preset name {text[:20]}...: {len(stem)} characters, at most {MAX_NAME}")
    if not _NAME.fullmatch(stem) or stem.endswith("."):
        raise UserError(
            f"preset name {text}: expected letters, digits and . _ - (starting with a letter or digit), e.g. my-preset"
        )
    if stem.split(".")[0].lower() in RESERVED_NAMES:
        raise UserError(f"preset name {text}: a name reserved for a device, pick another")
    return stem + suffix


def safe_name(name: str, *, suffix: str = "", default: str = "file", limit: int = 120) -> str:
    """A file name without folders or odd characters (for uploads), at most ``limit`` characters;
    a long name is cut before its extension, so the extension (which says the kind of file) stays."""
    base = os.path.basename((name or "").replace("\\", "/")).strip()
    base = _SAFE.sub("_", base).strip("._") or default
    if suffix and not base.lower().endswith(suffix):
        base += suffix
    if len(base) > limit:
        stem, dot, ext = base.rpartition(".")
        ext = (dot + ext) if stem and len(ext) <= 16 else ""
        base = (base[: len(base) - len(ext)] if ext else base)[: limit - len(ext)].rstrip("._") + ext
    return base
