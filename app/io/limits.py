"""Limits on what an input may make uavtune do: pixels per image, bytes and nesting of text files.

- **Pixels**: an image or video frame may have at most :func:`max_pixels` pixels (default
  ``DEFAULT_MAX_PIXELS``, 8192 x 8192: 8K video fits twice over; the environment variable
  ``UAVTUNE_MAX_PIXELS`` overrides it). The size is read from the file's header (PNG, JPEG, BMP,
  GIF, WebP, TIFF) *before* decoding, so a small file that declares a huge image (a
  decompression bomb) is refused in constant memory. OpenCV's own limit
  (``OPENCV_IO_MAX_IMAGE_PIXELS``) is set to the same value for the formats not parsed here.
- **Text files** (presets, camera, runway JSON, YAML): at most :func:`max_text_bytes` bytes
  (default 16 MB, ``UAVTUNE_MAX_TEXT_MB``), nested at most ``MAX_DEPTH`` levels, integers of at
  most ``MAX_INT_DIGITS`` digits: the parsers never recurse without bound.
- **Text logs** (telemetry CSV, DJI ``.SRT``, ArduPilot text logs): at most
  :func:`max_log_bytes` bytes (default 256 MB, ``UAVTUNE_MAX_LOG_MB``), from the file's size
  before it is read. Logs grow with the flight (a DJI subtitle file holds about 10 MB per hour of
  video, a 100 Hz CSV about 20 MB), so their limit is larger than that of a preset or a camera file;
  the binary logs (PX4 ULog, ArduPilot ``.bin`` / ``.tlog``) are read by their own libraries.
"""

from __future__ import annotations

import json
import os
import re
import struct

from uavtune.errors import UserError, check_input_file
from uavtune.pipelines.params import brief

DEFAULT_MAX_PIXELS = 8192 * 8192
DEFAULT_MAX_TEXT_MB = 16.0
DEFAULT_MAX_LOG_MB = 256.0
MAX_DEPTH = 64
MAX_INT_DIGITS = 40


def _env_number(name: str, default: float) -> float:
    raw = os.environ.get(name, "").strip()
    if not raw:
        return default
    try:
        v = float(raw)
    except ValueError:
        raise UserError(f"{name}={raw!r}: expected a positive number") from None
    if not (v > 0 and v < 1e15):
        raise UserError(f"{name}={raw!r}: expected a positive number")
    return v


def max_pixels() -> int:
    """The largest image (width x height) any source or reference may have."""
    return int(_env_number("UAVTUNE_MAX_PIXELS", DEFAULT_MAX_PIXELS))


def max_text_bytes() -> int:
    return int(_env_number("UAVTUNE_MAX_TEXT_MB", DEFAULT_MAX_TEXT_MB) * 1024 * 1024)


def max_log_bytes() -> int:
    return int(_env_number("UAVTUNE_MAX_LOG_MB", DEFAULT_MAX_LOG_MB) * 1024 * 1024)


def check_log_file(path, where: str) -> None:
    """UserError when the text log at ``path`` is over :func:`max_log_bytes` (from stat, before
    reading; a missing file is left to the reader's own message)."""
    try:
        n = os.stat(path).st_size
    except (OSError, ValueError):
        return
    limit = max_log_bytes()
    if n > limit:
        raise UserError(
            f"{where}: {n / 1e6:.1f} MB, over the limit of {limit / 1e6:.0f} MB for a telemetry or log file "
            "(set UAVTUNE_MAX_LOG_MB to raise it)"
        )


def check_pixels(width: int, height: int, where: str, limit: int | None = None) -> None:
    """UserError when ``width`` x ``height`` is empty or over the pixel limit."""
    limit = max_pixels() if limit is None else int(limit)
    if width <= 0 or height <= 0:
        raise UserError(f"{where}: the image is {width}x{height} px, expected at least 1x1")
    if width * height > limit:
        raise UserError(
            f"{where}: the image is {width}x{height} px ({width * height / 1e6:.0f} MP), over the limit of "
            f"{limit / 1e6:.0f} MP (set UAVTUNE_MAX_PIXELS to raise it)"
        )


def _jpeg_size(b: bytes) -> tuple[int, int] | None:
    i = 2
    n = len(b)
    while i + 4 <= n:
        if b[i] != 0xFF:
            return None
        marker = b[i + 1]
        if marker == 0xFF:  # fill byte
            i += 1
            continue
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:
            i += 2
            continue
        (length,) = struct.unpack(">H", b[i + 2 : i + 4])
        if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):
            if i + 9 > n:
                return None
            h, w = struct.unpack(">HH", b[i + 5 : i + 9])
            return w, h
        if length < 2:
            return None
        i += 2 + length
    return None


def image_header_size(data: bytes | memoryview) -> tuple[int, int] | None:
    """(width, height) declared by an image file's header, or None for a format not parsed here."""
    b = bytes(data[: 1 << 16])
    if b.startswith(b"\x89PNG\r\n\x1a\n") and len(b) >= 24 and b[12:16] == b"IHDR":
        w, h = struct.unpack(">II", b[16:24])
        return w, h
    if b.startswith(b"\xff\xd8"):
        got = _jpeg_size(b)
        if got is None and len(data) > len(b):  # a long EXIF block before the frame header
            got = _jpeg_size(bytes(data[: 1 << 22]))
        return got
    if b.startswith(b"BM") and len(b) >= 26:
        w, h = struct.unpack("<ii", b[18:26])
        return abs(w), abs(h)
    if b[:6] in (b"GIF87a", b"GIF89a") and len(b) >= 10:
        return struct.unpack("<HH", b[6:10])
    if b.startswith(b"RIFF") and b[8:12] == b"WEBP" and len(b) >= 30:
        kind = b[12:16]
        if kind == b"VP8X":
            w = 1 + int.from_bytes(b[24:27], "little")
            h = 1 + int.from_bytes(b[27:30], "little")
            return w, h
        if kind == b"VP8 " and len(b) >= 30:
            w, h = struct.unpack("<HH", b[26:30])
            return w & 0x3FFF, h & 0x3FFF
        if kind == b"VP8L" and len(b) >= 25:
            bits = int.from_bytes(b[21:25], "little")
            return 1 + (bits & 0x3FFF), 1 + ((bits >> 14) & 0x3FFF)
    if b[:4] in (b"II*\x00", b"MM\x00*"):
        return _tiff_size(bytes(data[: 1 << 20]))
    return None


def _tiff_size(b: bytes) -> tuple[int, int] | None:
    e = "<" if b[:2] == b"II" else ">"
    try:
        (off,) = struct.unpack(e + "I", b[4:8])
        (count,) = struct.unpack(e + "H", b[off : off + 2])
        w = h = None
        for k in range(count):
            tag, typ, _, val = struct.unpack(e + "HHI4s", b[off + 2 + 12 * k : off + 14 + 12 * k])
            v = struct.unpack(e + ("H" if typ == 3 else "I"), val[: 2 if typ == 3 else 4])[0]
            if tag == 256:
                w = v
            elif tag == 257:
                h = v
        return (w, h) if w is not None and h is not None else None
    except struct.error:
        return None


def check_image_header(data, where: str, limit: int | None = None) -> None:
    """UserError when the encoded image ``data`` declares more pixels than the limit."""
    size = image_header_size(data)
    if size is not None:
        check_pixels(int(size[0]), int(size[1]), where, limit)


def set_opencv_limit() -> None:
    """OpenCV's own decoder limit to the same value (read once, when cv2 loads)."""
    try:
        os.environ.setdefault("OPENCV_IO_MAX_IMAGE_PIXELS", str(max_pixels()))
    except UserError:
        pass


# -- text ----------------------------------------------------------------------------------------
_STRING = re.compile(r'"(?:[^"\\]|\\.)*"', re.S)
_BRACKET = re.compile(r"[\[\]{}]")
_SURROGATE = re.compile(r"\\u[dD][89a-fA-F][0-9a-fA-F]{2}")


def check_text_size(n_bytes: int, where: str) -> None:
    limit = max_text_bytes()
    if n_bytes > limit:
        raise UserError(
            f"{where}: {n_bytes / 1e6:.1f} MB, over the limit of {limit / 1e6:.0f} MB for a text file "
            "(set UAVTUNE_MAX_TEXT_MB to raise it)"
        )


def check_depth(text: str, where: str, limit: int = MAX_DEPTH) -> None:
    """UserError when ``text`` (JSON or flow-style YAML) nests brackets deeper than ``limit``."""
    depth = 0
    for m in _BRACKET.finditer(_STRING.sub("", text)):
        if m.group() in "[{":
            depth += 1
            if depth > limit:
                raise UserError(f"{where}: nested more than {limit} levels deep (expected a flat file)")
        else:
            depth -= 1


def _int(s: str) -> int:
    digits = len(s.lstrip("-"))
    if digits > MAX_INT_DIGITS:
        raise ValueError(f"a number with {digits} digits")
    return int(s)


def _unique_keys(where: str):
    def hook(pairs):
        out = dict(pairs)
        if len(out) != len(pairs):
            seen: set = set()
            for k, _ in pairs:
                if k in seen:
                    raise UserError(f"{where}: key {brief(k)} appears twice")
                seen.add(k)
        return out

    return hook


def parse_json(text: str, where: str, **kw):
    """``json.loads`` within the limits above; UserError (one line) for anything it refuses: a key
    that appears twice in an object (JSON would keep the last silently: a hand-edited file's typo),
    and a string holding half of a UTF-16 surrogate pair (``"\\ud800"``): JSON allows the escape,
    but it is not a character, and the text could never be written or printed again."""
    check_text_size(len(text.encode("utf-8", "surrogatepass")), where)
    check_depth(text, where)
    kw.setdefault("object_pairs_hook", _unique_keys(where))
    try:
        data = json.loads(text, parse_int=_int, **kw)
    except json.JSONDecodeError as e:
        raise UserError(f"{where}: not valid JSON at line {e.lineno} column {e.colno}: {e.msg}") from None
    except RecursionError:
        raise UserError(f"{where}: nested too deeply (expected a flat file)") from None
    except ValueError as e:
        raise UserError(f"{where}: {e} (expected at most {MAX_INT_DIGITS} digits)") from None
    if _SURROGATE.search(text):
        try:
            json.dumps(data, ensure_ascii=False).encode("utf-8")
        except UnicodeEncodeError as e:
            raise UserError(
                f"{where}: the escape \\u{ord(e.object[e.start]):04x} is half of a UTF-16 surrogate pair, "
                "not a character (expected text)"
            ) from None
    return data


def parse_yaml(text: str, where: str):
    """``yaml.safe_load`` within the limits above, without aliases and with each key of a mapping
    once (YAMLError is the caller's to word). An alias (``*name``) repeats a node without copying
    it, so a file of a few hundred bytes can stand for billions of values (a "billion laughs"):
    a camera file never needs one, and refusing them keeps a hostile file in constant memory."""
    import yaml

    check_text_size(len(text.encode("utf-8", "surrogatepass")), where)
    check_depth(text, where)
    try:
        return yaml.load(text, Loader=_loader())
    except RecursionError:
        raise UserError(f"{where}: nested too deeply (expected a flat file)") from None


_LOADER = None


def _loader():
    """yaml.SafeLoader refusing aliases and keys that appear twice in a mapping (made once)."""
    global _LOADER
    if _LOADER is not None:
        return _LOADER
    import yaml

    class Loader(yaml.SafeLoader):
        def compose_node(self, parent, index):
            if self.check_event(yaml.AliasEvent):
                event = self.peek_event()
                raise yaml.composer.ComposerError(
                    None, None, f"alias *{event.anchor} (anchors and aliases are not accepted)", event.start_mark
                )
            return super().compose_node(parent, index)

        def construct_mapping(self, node, deep=False):
            seen = set()
            for key_node, _ in node.value:
                key = self.construct_object(key_node, deep=deep)
                if not isinstance(key, (str, int, float, bool)):
                    continue  # an unhashable key: SafeLoader's own error
                if key in seen:
                    raise yaml.constructor.ConstructorError(
                        None, None, f"key {brief(key)} appears twice", key_node.start_mark
                    )
                seen.add(key)
            return super().construct_mapping(node, deep)

    _LOADER = Loader
    return Loader


def read_text(path, where: str, encoding: str = "utf-8-sig") -> str:
    """A text file's content after the checks: a regular file (a FIFO or a device is refused
    before it is opened), of at most :func:`max_text_bytes` bytes (from stat, before reading);
    a UTF-8 byte-order mark (as Windows editors write it) is dropped."""
    check_input_file(path, folder_ok=True)  # a folder: the caller's open says so
    try:
        check_text_size(os.stat(path).st_size, where)
    except OSError:
        pass  # reading says why
    with open(path, encoding=encoding) as f:
        return f.read(max_text_bytes() + 1)
