"""Re-running a pipeline for the frame on screen: :class:`Runner` keeps a pipeline in step with
the frame shown (one ``step`` during playback, reset and two frames after a seek or a parameter
change); :class:`FrameCache` keeps the last decoded frames for scrubbing and for A and B."""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable, Iterable
from typing import Any

#: the most decoded pixels the frame cache keeps, in bytes: 24 frames of 640x512, but not 24 of 8K
#: (100 MB each); it keeps at least MIN_FRAMES whatever their size
CACHE_BYTES = 256 * 1024 * 1024
MIN_FRAMES = 2


def _nbytes(frame: Any) -> int:
    image = getattr(frame, "image", None)
    return int(getattr(image, "nbytes", 0))


class FrameCache:
    """``read(i)`` with a small LRU of decoded frames (scrubbing back and forth, A and B): at most
    ``size`` frames and ``max_bytes`` of pixels, and always the last :data:`MIN_FRAMES` read (a
    pipeline re-run steps the previous frame and this one)."""

    def __init__(self, read: Callable[[int], Any], size: int = 24, max_bytes: int = CACHE_BYTES):
        self._read = read
        self._size = size
        self._max_bytes = max_bytes
        self._lru: OrderedDict[int, Any] = OrderedDict()
        self._bytes = 0
        self.reads = 0

    def __call__(self, index: int):
        fr = self._lru.get(index)
        if fr is not None:
            self._lru.move_to_end(index)
            return fr
        fr = self._read(index)
        self.reads += 1
        self._lru[index] = fr
        self._bytes += _nbytes(fr)
        while len(self._lru) > self._size or (self._bytes > self._max_bytes and len(self._lru) > MIN_FRAMES):
            self._bytes -= _nbytes(self._lru.popitem(last=False)[1])
        return fr


def freeze(params: dict[str, Any]) -> tuple:
    return tuple(sorted(params.items()))


class Runner:
    """A pipeline kept in step with the frame on screen.

    - the next frame with the same parameters: one ``step`` (playback keeps tracks and tails);
    - the same frame, parameters and wanted intermediates: the cached result;
    - anything else (a seek, a parameter change, another intermediate): ``reset()``, then
      ``step(previous frame)`` and ``step(frame)``, so a two-frame method has its pair. A change
      of a parameter declared with ``resets=False`` takes the same path, because the state
      after frame k cannot redo frame k.
    """

    def __init__(self, make: Callable[[dict[str, Any]], Any]):
        self._make = make
        self.pipe = None
        self._pkey: tuple | None = None
        self.index: int | None = None
        self.result = None
        self._want: frozenset = frozenset()
        self.last_how = ""
        self.fresh = False  # the current result came from reset + (previous, this frame)

    def invalidate(self) -> None:
        self.pipe = None
        self.index = None
        self.result = None

    def will_reset(self, index: int, params: dict[str, Any], want: Iterable[str] = ()) -> bool:
        """Whether :meth:`run` with these arguments would start over (reset + two frames)."""
        if self.pipe is None or freeze(params) != self._pkey or frozenset(want) != self._want:
            return True
        if self.index == index and self.result is not None:
            return False
        return not (self.index is not None and index == self.index + 1)

    def force_fresh(self, index: int) -> None:
        """Make the next :meth:`run` for ``index`` start over unless its result already did.

        A/B compare: when one set starts over, the other must too, or the two results would
        differ by their history (tracks grown over a playback) rather than by their parameters."""
        if not (self.index == index and self.fresh):
            self.index = None

    def run(self, index: int, params: dict[str, Any], read: Callable[[int], Any], want: Iterable[str] = ()) -> Any:
        want = frozenset(want)
        pkey = freeze(params)
        if self.pipe is None:
            self.pipe = self._make(dict(params))
            self._pkey = pkey
            self.index = None
        elif pkey != self._pkey:
            self.pipe.set_params(dict(params))
            self._pkey = pkey
            self.index = None
        if want != self._want:
            self._want = want
            self.pipe.want = set(want)
            if self.index == index:
                self.index = None
        if self.index == index and self.result is not None:
            self.last_how = "cached"
            return self.result
        sequential = self.index is not None and index == self.index + 1
        self.index = None  # unknown until this run completes
        if sequential:
            res = self.pipe.step(read(index))
            self.last_how = "step"
            self.fresh = False
        else:
            self.pipe.reset()
            if index > 0:
                try:
                    self.pipe.step(read(index - 1))
                except Exception:
                    self.pipe.reset()  # a corrupt previous frame: start from this one
            res = self.pipe.step(read(index))
            self.last_how = "reset+2"
            self.fresh = True
        self.index = index
        self.result = res
        return res
