"""A small progress bar on stderr: shown on a terminal, silent under --quiet or a pipe.

One counter (frames of a run, trials of a study), or two for a batch: the flights finished and,
under them, the frames processed of all flights (``frames_total``), from which the rate and the
time left are estimated (a batch of long videos moves between two finished flights too).
"""

from __future__ import annotations

import sys
import time


def _bar(frac: float, width: int) -> str:
    return "#" * int(min(1.0, max(0.0, frac)) * width)


class Progress:
    def __init__(
        self,
        total: int | None,
        label: str = "",
        enabled: bool | None = None,
        stream=None,
        *,
        unit: str = "",
        frames_total: int | None = None,
    ):
        self.stream = stream or sys.stderr
        self.total = total if total and total > 0 else None
        self.label = label
        self.unit = unit  # what the main counter counts, when it is not frames ("flights")
        self.enabled = self.stream.isatty() if enabled is None else enabled
        self.n = 0
        self.frames_total = frames_total if frames_total and frames_total > 0 else None
        self.frames_n = 0
        self.t0 = time.perf_counter()
        self._last = 0.0

    def update(self, n: int = 1) -> None:
        self.n += n
        self._show()

    def frames(self, n: int = 1) -> None:
        """``n`` more frames processed (the second counter)."""
        self.frames_n += n
        self._show()

    def _show(self) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        if now - self._last < 0.1 and (self.total is None or self.n < self.total):
            return
        self._last = now
        dt = max(1e-9, now - self.t0)
        if self.unit:  # two counters: the main one, and the frames under it
            width = 20
            msg = f"\r{self.label} [{_bar(self.n / self.total if self.total else 0, width):<{width}}] {self.n}"
            msg += f"/{self.total}" if self.total else ""
            msg += f" {self.unit}"
            rate = self.frames_n / dt
            if self.frames_total:
                frac = self.frames_n / self.frames_total
                eta = (self.frames_total - self.frames_n) / rate if rate > 0 else 0
                msg += f" [{_bar(frac, width):<{width}}] {self.frames_n}/{self.frames_total} frames"
                msg += f" {rate:5.1f} fps ETA {eta:4.0f}s"
            else:
                msg += f", {self.frames_n} frames {rate:5.1f} fps"
        elif self.total:
            rate = self.n / dt
            eta = (self.total - self.n) / rate if rate > 0 else 0
            bar = _bar(self.n / self.total, 30)
            msg = f"\r{self.label} [{bar:<30}] {self.n}/{self.total} {rate:5.1f} fps ETA {eta:4.0f}s"
        else:
            msg = f"\r{self.label} {self.n} frames {self.n / dt:5.1f} fps"
        self.stream.write(msg)
        self.stream.flush()

    def close(self) -> None:
        if self.enabled:
            self._last = 0.0
            self._show()  # the last counts, whatever the throttle held back
            self.stream.write("\n")
            self.stream.flush()
