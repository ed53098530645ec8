"""Frame sources: a video file, an image folder, a single image, or a bundled ``sample:NAME``.

Every source gives :class:`uavtune.pipelines.base.Frame` objects (index, t in seconds, BGR uint8
image) in two ways:

- ``iter(source)``: sequential and fast. For a video this is one ``cap.read()`` per frame, no
  seeking and no copies. Frames that fail to decode are skipped and counted in
  ``source.skipped`` / ``source.skipped_indices`` (reset at the start of every iteration), so a
  pipeline never sees a hole as a frame but the index still says where it was.
- ``source.read(index)``: random access for the GUI's scrubbing. Raises ``IndexError`` outside
  ``0 <= index < len(source)`` and :class:`CorruptFrame` for a frame that does not decode.
  ``read(index)`` returns the same pixels as the ``index``-th frame of the iteration.

Indices count the frames *in the stream*, corrupt ones included: a frame skipped while
iterating keeps its index, and the next good frame has the next index.

Video time stamps come from the container (the pts of the decoded frame, OpenCV's
``CAP_PROP_POS_MSEC`` after a read) unless ``fps`` is given, in which case ``t = index / fps``.
A video whose container gives neither a usable frame rate nor advancing time stamps is refused
without ``fps`` (every frame would be at t = 0).

Video length: ``len()`` is the container's frame count. For containers that store it (mp4/mov)
it is exact; for others OpenCV estimates it from the duration. ``length_exact`` says whether the
number is known to be right: it becomes True after one complete iteration, which replaces the
count with the number of frames actually in the stream. A corrupt frame at the very end of a
video cannot be told from the end of the stream; it is treated as the end.

Image folders: natural sort order ("img2" before "img10"), only image files (see
:data:`IMAGE_EXTENSIONS`), other files ignored. The frame size is that of the first decodable
image; an image of another size is treated like a corrupt one (skipped and counted while
iterating, :class:`CorruptFrame` from ``read``), because a pipeline cannot compare frames of
different sizes; so is an image over the pixel limit (:mod:`uavtune.io.limits`), refused from its
header. The frame rate comes from ``fps``, else from a sidecar ``fps.txt`` (one
number) or ``source.json`` (``{"fps": N}``) in the folder; there is no default.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np

from uavtune.errors import UserError, check_input_file
from uavtune.io.ffmpeg_log import captured_stderr, write_back
from uavtune.io.files import opencv_path
from uavtune.io.limits import check_image_header, check_pixels, read_text
from uavtune.pipelines.base import Frame

IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")

#: after this many consecutive failed reads inside the stream, a video is taken to have ended
_MAX_CONSECUTIVE_FAILURES = 64


class CorruptFrame(UserError):
    """One frame of a source could not be decoded (or has another size than the others)."""


def natural_key(name: str) -> tuple:
    """Sort key that orders digit runs by value: "img2" < "img10" (case-insensitive)."""
    parts = [p for p in re.split(r"(\d+)", name) if p]
    key = tuple((0, int(p)) if p.isdigit() else (1, p.casefold()) for p in parts)
    return key + ((2, name),)  # ties ("img02" vs "img2", "A" vs "a"): by the plain name


#: the frame rates a source may have (a time lapse of one frame in 1000 s up to a high-speed camera)
MIN_FPS, MAX_FPS = 0.001, 10000.0
#: the smallest frame any pipeline can work on, pixels per side (the session checks it)
MIN_FRAME_PX = 16


def _check_fps(fps: float | None, where: str) -> float | None:
    if fps is None:
        return None
    try:
        f = float(fps)
    except (TypeError, ValueError):
        f = float("nan")
    if not (math.isfinite(f) and MIN_FPS <= f <= MAX_FPS):
        raise UserError(f"{where}: fps = {fps!r} is not valid: expected {MIN_FPS:g} to {MAX_FPS:g} frames per second")
    return f


def _decode_image(path: str | os.PathLike) -> np.ndarray | None:
    """BGR uint8 image, or None when the file does not decode. Works for any path encoding."""
    try:
        data = np.fromfile(str(path), dtype=np.uint8)
    except OSError:
        return None
    if data.size == 0:
        return None
    check_image_header(data, str(path))
    img = cv2.imdecode(data, cv2.IMREAD_COLOR)
    if img is None or img.size == 0:
        return None
    return img


class Source:
    """Base class; see the module docstring for the contract."""

    kind: str = ""

    def __init__(self, path: str, fps: float | None, width: int, height: int):
        self.path = path
        self.fps = fps
        self.width = int(width)
        self.height = int(height)
        self.spec = path  # what the user asked for (``sample:NAME`` for samples)
        check_pixels(self.width, self.height, path)
        self.skipped = 0
        self.skipped_indices: list[int] = []

    def files_read(self) -> dict[str, str]:
        """The files this source reads, by what they are (an output must be none of them)."""
        return {"source": str(self.path)}

    @property
    def frame_size(self) -> tuple[int, int]:
        """(width, height) of every frame this source yields."""
        return self.width, self.height

    @property
    def length_exact(self) -> bool:
        return True

    def __len__(self) -> int:  # pragma: no cover - overridden
        raise NotImplementedError

    def read(self, index: int) -> Frame:  # pragma: no cover - overridden
        raise NotImplementedError

    def __iter__(self) -> Iterator[Frame]:  # pragma: no cover - overridden
        raise NotImplementedError

    def close(self) -> None:
        pass

    def _check_index(self, index: int) -> int:
        index = int(index)
        if index < 0 or index >= len(self):
            raise IndexError(f"{self.path}: frame {index} is outside 0..{len(self) - 1}")
        return index

    def _skip(self, index: int) -> None:
        self.skipped += 1
        self.skipped_indices.append(index)

    def __enter__(self) -> Source:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        fps = "?" if self.fps is None else f"{self.fps:g}"
        return f"<{type(self).__name__} {self.path!r} {self.width}x{self.height} {len(self)} frames @ {fps} fps>"


# -- video ---------------------------------------------------------------------------------------
def _open_capture(path: str, messages: list[str] | None = None) -> cv2.VideoCapture | None:
    """The file opened by OpenCV's FFmpeg backend, else any backend; None when neither can. With
    ``messages``, what FFmpeg says while trying goes there (distinct lines, in order), not to the
    terminal, when the file cannot be opened; when it can, FFmpeg's lines are written as usual."""
    said: list[str] = []
    raw: list[str] = []
    with contextlib.ExitStack() as stack:
        if messages is not None:
            stack.enter_context(captured_stderr(said, raw))
        cap = None
        for api in (cv2.CAP_FFMPEG, cv2.CAP_ANY):
            try:
                c = cv2.VideoCapture(opencv_path(path), api)
            except cv2.error:
                continue
            if c.isOpened():
                cap = c
                break
            c.release()
    if messages is not None:
        if cap is not None:
            write_back(raw)
        messages.extend(dict.fromkeys(said))
    return cap


def _stamps_advance(path: str) -> bool:
    """Whether the video's second frame has a time stamp after the first's (True for a video of
    one frame, which needs no time); asked only of a video whose frame rate is unusable."""
    cap = _open_capture(path)
    if cap is None:
        return True  # opening it again fails: the caller says so when it iterates
    try:
        if not cap.read()[0] or not cap.read()[0]:
            return True
        ms = cap.get(cv2.CAP_PROP_POS_MSEC)
        return math.isfinite(ms) and ms > 0
    finally:
        cap.release()


def _not_a_video(path: str, said: list[str]) -> UserError:
    """The one-line error for a file no backend opens, with what FFmpeg said about it."""
    if mp4_without_index(path):
        return UserError(
            f"{path}: an MP4 / MOV without its index (no 'moov' box): the recording or the copy was cut "
            "short, so its frames cannot be found"
        )
    ffmpeg = f"; FFmpeg: {'; '.join(said[:2])}" if said else ""
    return UserError(
        f"{path}: cannot be opened as a video or an image "
        f"(expected a video file, an image, an image folder or sample:NAME){ffmpeg}"
    )


def mp4_without_index(path: str) -> bool:
    """Whether ``path`` is an MP4 / MOV (an ``ftyp`` box first) whose top-level boxes hold no
    ``moov``, the index a player needs: a recording cut short (power lost, a copy that did not
    finish) keeps its frames in ``mdat`` but cannot be opened. Reads only the box headers."""
    try:
        with open(opencv_path(path), "rb") as f:
            size = os.fstat(f.fileno()).st_size
            pos, first = 0, True
            while pos + 8 <= size:
                f.seek(pos)
                head = f.read(16)
                n, kind = int.from_bytes(head[:4], "big"), head[4:8]
                if first and kind != b"ftyp":
                    return False
                first = False
                if kind == b"moov":
                    return False
                if n == 1 and len(head) == 16:
                    n = int.from_bytes(head[8:16], "big")
                elif n == 0:
                    n = size - pos
                if n < 8:
                    break
                pos += n
    except OSError:
        return False
    return not first


class VideoSource(Source):
    kind = "video"

    def __init__(self, path: str, fps: float | None = None, *, cap: cv2.VideoCapture | None = None):
        said: list[str] = []
        cap = cap if cap is not None else _open_capture(path, said)
        if cap is None:
            raise _not_a_video(path, said)
        try:  # the container's declared size, before a frame is decoded
            check_pixels(
                int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)) or 1, int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)) or 1, path
            )
        except UserError:
            cap.release()
            raise
        ok, first = cap.read()
        if not ok or first is None:
            cap.release()
            raise UserError(f"{path}: the video has no decodable frames")
        container_fps = cap.get(cv2.CAP_PROP_FPS)
        self.container_fps = container_fps if math.isfinite(container_fps) and 0 < container_fps < 10000 else None
        if fps is None and self.container_fps is None and not _stamps_advance(path):
            cap.release()  # every frame would be at t = 0: time and speeds would be meaningless
            raise UserError(
                f"{path}: the container's frame rate ({container_fps:g} fps) is unusable and its frames "
                "carry no time stamps: pass --fps"
            )
        self._fps_override = fps
        super().__init__(path, fps if fps is not None else self.container_fps, first.shape[1], first.shape[0])
        count = cap.get(cv2.CAP_PROP_FRAME_COUNT)
        self._count = int(count) if math.isfinite(count) and count >= 1 else 1
        self._declared = self._count  # the container's count, kept after an iteration corrects it
        #: frames the container declares past the end of the decodable stream (a cut file): set by an
        #: iteration when they are more than 1 % of the count (an estimated count may be off by a frame)
        self.missing_at_end = 0
        self._exact = False
        self._cap = cap
        self._next = 1  # index the next plain cap.read() of self._cap returns
        self._first = (first, self._time(cap, 0))

    # -- helpers -----------------------------------------------------------------------------
    def _time(self, cap: cv2.VideoCapture, index: int) -> float:
        if self._fps_override is not None:
            return index / self._fps_override
        ms = cap.get(cv2.CAP_PROP_POS_MSEC)
        if math.isfinite(ms) and ms >= 0 and (ms > 0 or index == 0):
            return ms / 1000.0
        return index / self.container_fps if self.container_fps else 0.0

    def _reopen(self) -> cv2.VideoCapture:
        if self._cap is not None:
            self._cap.release()
        self._cap = _open_capture(self.path)
        if self._cap is None:
            raise UserError(f"{self.path}: the video can no longer be opened")
        self._next = 0
        return self._cap

    def _corrupt(self, index: int) -> CorruptFrame:
        hint = "" if self._exact else " (or past the real end: the container's frame count is an estimate)"
        return CorruptFrame(f"{self.path}: frame {index} could not be decoded{hint}")

    @property
    def length_exact(self) -> bool:
        return self._exact

    def __len__(self) -> int:
        return self._count

    # -- random access -----------------------------------------------------------------------
    def read(self, index: int) -> Frame:
        index = self._check_index(index)
        if index == 0 and self._first is not None:
            img, t = self._first
            return Frame(0, t, img.copy())
        cap = self._cap if self._cap is not None else self._reopen()
        if index != self._next:
            cap.set(cv2.CAP_PROP_POS_FRAMES, index)
            ok, img = cap.read()
            # OpenCV seeks by time stamp and can land elsewhere (e.g. behind a corrupt frame):
            # verify, and fall back to decoding from the start, which matches the iteration.
            if ok and int(round(cap.get(cv2.CAP_PROP_POS_FRAMES))) == index + 1:
                t = self._time(cap, index)
                self._next = index + 1
                return Frame(index, t, img)
            return self._read_from_start(index)
        ok, img = cap.read()
        if not ok:
            self._reopen()  # a failed read can leave the decoder unable to seek
            raise self._corrupt(index)
        self._next = index + 1
        return Frame(index, self._time(cap, index), img)

    def _read_from_start(self, index: int) -> Frame:
        cap = self._reopen()
        failures = 0
        i = 0
        while i < index:
            if cap.grab():
                failures = 0
            else:
                failures += 1
                if failures >= _MAX_CONSECUTIVE_FAILURES:
                    self._reopen()
                    raise self._corrupt(index)
            i += 1
        ok, img = cap.read()
        if not ok:
            self._reopen()
            raise self._corrupt(index)
        self._next = index + 1
        return Frame(index, self._time(cap, index), img)

    # -- sequential --------------------------------------------------------------------------
    def __iter__(self) -> Iterator[Frame]:
        self.skipped = 0
        self.skipped_indices = []
        cap = _open_capture(self.path)
        if cap is None:
            raise UserError(f"{self.path}: the video can no longer be opened")
        try:
            index = 0
            pending: list[int] = []  # failed reads not yet known to be inside the stream
            while True:
                ok, img = cap.read()
                if ok:
                    for j in pending:
                        self._skip(j)
                    pending = []
                    yield Frame(index, self._time(cap, index), img)
                else:
                    pending.append(index)
                    if index >= self._count or len(pending) >= _MAX_CONSECUTIVE_FAILURES:
                        break
                index += 1
            # trailing failures cannot be told from the end of the stream: the stream ends there
            self._count = max(1, pending[0] if pending else index)
            self._exact = True
            short = self._declared - self._count
            self.missing_at_end = short if short > max(1, self._declared // 100) else 0
        finally:
            cap.release()

    def close(self) -> None:
        if self._cap is not None:
            self._cap.release()
            self._cap = None
        self._first = None


# -- image folder --------------------------------------------------------------------------------
def _sidecar_fps(folder: Path) -> float | None:
    txt = folder / "fps.txt"
    js = folder / "source.json"
    if js.is_file():
        try:
            data = json.loads(read_text(js, str(js)))
        except (OSError, UnicodeDecodeError) as e:
            raise UserError(f"{js}: cannot be read ({e})") from None
        except json.JSONDecodeError as e:
            raise UserError(f"{js}: not valid JSON at line {e.lineno} column {e.colno}: {e.msg}") from None
        if not isinstance(data, dict) or "fps" not in data:
            raise UserError(f'{js}: expected {{"fps": N}} (frames per second)')
        value = data["fps"]
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise UserError(f"{js}: fps = {value!r} is not valid: expected a positive number")
        return _check_fps(value, str(js))
    if txt.is_file():
        try:
            text = read_text(txt, str(txt)).strip()
        except (OSError, UnicodeDecodeError) as e:
            raise UserError(f"{txt}: cannot be read ({e})") from None
        try:
            value = float(text)
        except ValueError:
            raise UserError(
                f"{txt}: {text[:40]!r} is not valid: expected one positive number (frames per second)"
            ) from None
        return _check_fps(value, str(txt))
    return None


class FolderSource(Source):
    kind = "folder"

    def __init__(self, path: str, fps: float | None = None):
        folder = Path(path)
        try:
            entries = list(folder.iterdir())
        except OSError as e:
            raise UserError(f"{path}: cannot list the folder ({e.strerror or e})") from None
        files = [
            p for p in entries if p.suffix.lower() in IMAGE_EXTENSIONS and not p.name.startswith(".") and p.is_file()
        ]
        if not files:
            raise UserError(f"{path}: the folder has no images (expected {', '.join(IMAGE_EXTENSIONS)})")
        files.sort(key=lambda p: natural_key(p.name))
        if fps is None:
            fps = _sidecar_fps(folder)
        if fps is None:
            raise UserError(
                f'{path}: image folder needs a frame rate: pass --fps or put {{"fps": N}} in {folder / "source.json"}'
            )
        self.files = files
        #: the files that were links when the folder was opened: one that becomes a link later (put
        #: there by someone else who can write in the folder) is not followed
        self._links = {p for p in files if p.is_symlink()}
        first = None
        over = ""  # the first image over the pixel limit: the reason when none decodes
        for p in files:
            try:
                first = _decode_image(p)
            except UserError as e:
                over = over or str(e)
                continue
            if first is not None:
                break
        if first is None:
            raise UserError(
                f"{path}: none of the {len(files)} images in the folder can be decoded" + (f" ({over})" if over else "")
            )
        super().__init__(path, fps, first.shape[1], first.shape[0])

    def __len__(self) -> int:
        return len(self.files)

    def files_read(self) -> dict[str, str]:
        """The folder, its frame-rate sidecar and every image of it."""
        out = super().files_read()
        for name in ("source.json", "fps.txt"):
            if (Path(self.path) / name).is_file():
                out[f"{name} of the source"] = str(Path(self.path) / name)
        out.update({f"frame {p.name} of the source": str(p) for p in self.files})
        return out

    def _load(self, index: int) -> tuple[np.ndarray | None, str]:
        f = self.files[index]
        if f not in self._links and f.is_symlink():
            return None, f"{f}: became a link after the folder was opened (not followed)"
        try:
            img = _decode_image(f)
        except UserError as e:  # over the pixel limit: refused from its header, like a corrupt image
            return None, str(e)
        if img is None:
            return None, f"{self.files[index]}: the image cannot be decoded"
        if (img.shape[1], img.shape[0]) != (self.width, self.height):
            return None, (
                f"{self.files[index]}: the image is {img.shape[1]}x{img.shape[0]} "
                f"but the folder's frames are {self.width}x{self.height}"
            )
        return img, ""

    def read(self, index: int) -> Frame:
        index = self._check_index(index)
        img, why = self._load(index)
        if img is None:
            raise CorruptFrame(why)
        return Frame(index, index / self.fps, img)

    def __iter__(self) -> Iterator[Frame]:
        self.skipped = 0
        self.skipped_indices = []
        for index in range(len(self.files)):
            img, _ = self._load(index)
            if img is None:
                self._skip(index)
                continue
            yield Frame(index, index / self.fps, img)


# -- single image --------------------------------------------------------------------------------
class ImageSource(Source):
    kind = "image"

    def __init__(self, path: str, fps: float | None = None, image: np.ndarray | None = None):
        img = image if image is not None else _decode_image(path)
        if img is None:
            raise UserError(f"{path}: the image cannot be decoded")
        super().__init__(path, fps, img.shape[1], img.shape[0])
        self._image = img

    def __len__(self) -> int:
        return 1

    def read(self, index: int) -> Frame:
        self._check_index(index)
        return Frame(0, 0.0, self._image.copy())

    def __iter__(self) -> Iterator[Frame]:
        self.skipped = 0
        self.skipped_indices = []
        yield Frame(0, 0.0, self._image.copy())


# -- entry point ---------------------------------------------------------------------------------
def _sample_source(name: str) -> Path:
    from uavtune.synth.samples import sample_path  # lazy: the samples module is heavier and optional here

    folder = Path(sample_path(name))
    meta = folder / "sample.json"
    try:
        data = json.loads(meta.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise UserError(
            f"{meta}: missing (sample {name!r} is incomplete: run `uavtune samples --regenerate`)"
        ) from None
    except (OSError, UnicodeDecodeError) as e:
        raise UserError(f"{meta}: cannot be read ({e})") from None
    except json.JSONDecodeError as e:
        raise UserError(f"{meta}: not valid JSON at line {e.lineno} column {e.colno}: {e.msg}") from None
    if not isinstance(data, dict) or not isinstance(data.get("source"), str) or not data["source"]:
        raise UserError(f"{meta}: missing key 'source' (expected the file name of the sample's video or images)")
    return folder / data["source"]


def open_source(spec: str | os.PathLike, *, fps: float | None = None, image_topic: str | None = None) -> Source:
    """Open a video file, an image folder, a single image, a ROS bag / MCAP file or ``sample:NAME``."""
    spec_s = os.fspath(spec)
    fps = _check_fps(fps, "--fps")
    if spec_s.startswith("sample:"):
        name = spec_s[len("sample:") :].strip()
        if not name:
            raise UserError(f"{spec_s!r}: expected sample:NAME")
        src = open_source(_sample_source(name), fps=fps)
        src.spec = spec_s
        return src
    path = Path(spec_s)
    try:
        size = os.stat(spec_s).st_size
    except FileNotFoundError:
        if os.path.islink(spec_s):
            raise UserError(f"{spec_s}: a link to {os.readlink(spec_s)}, which does not exist") from None
        raise UserError(f"{spec_s}: no such file or folder") from None
    except (OSError, ValueError) as e:  # a loop of links, a name too long, no permission
        raise UserError(f"{spec_s}: cannot be opened ({getattr(e, 'strerror', None) or e})") from None
    check_input_file(spec_s, folder_ok=True)
    if size == 0 and path.is_file():
        raise UserError(f"{spec_s}: the file is empty (0 bytes), expected a video, an image or an image folder")
    from uavtune.io.rosbag import is_bag

    if is_bag(path):  # a ROS bag / MCAP: its image topic (uavtune.io.rosbag)
        from uavtune.io.rosbag import BagSource

        return BagSource(spec_s, image_topic=image_topic, fps=fps)
    if path.is_dir():
        return FolderSource(spec_s, fps)
    if path.suffix.lower() in IMAGE_EXTENSIONS:
        return ImageSource(spec_s, fps)
    # anything else: a video, or an image with an unusual extension
    said: list[str] = []
    cap = _open_capture(spec_s, said)
    if cap is None:
        img = _decode_image(spec_s)
        if img is not None:
            return ImageSource(spec_s, fps, image=img)
        raise _not_a_video(spec_s, said)
    return VideoSource(spec_s, fps, cap=cap)
