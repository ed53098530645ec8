"""The picture: the frame with its overlay as a JPEG in an ``<img>`` of the docked "Frame" panel.

Not the 3D viewport's background: in a browser without a GPU every background update costs
several software-WebGL frames, an ``<img>`` in a docked HTML panel is on screen several times
sooner (the package docstring has the figures). Each picture is a new HTML element, so a picture
that arrives before the last one decoded never leaves the panel blank. CSS fits the picture into
the panel, so resizing the window or the panel needs nothing from the server.

- :class:`FramePanel` -- the docked panel, shown to fill the window beside the control panel
  once the screen's device-pixel ratio is measured (:func:`screen_ratio`);
- :func:`compose` -- one frame's picture: set A's overlay, or A and B side by side, one above
  the other or as a wipe;
- :func:`picture_html` -- the panel's content; :data:`PICTURE_PROBE_JS` -- a page script for the
  tests and the benchmark that records when each picture is on screen;
- :func:`letterbox`, :func:`side_by_side`, :func:`wipe` -- composing pictures.
"""

from __future__ import annotations

import base64
import heapq
import itertools
import math
import threading
import time
from typing import Any

import cv2
import numpy as np

from uavtune.families import draw as overlay
from uavtune.families import render
from uavtune.gui.state import VIEWPORTS, Desired, TabContext

JPEG_QUALITY = 80

#: the Frame panel's tab header, CSS px (viser 1.1); the picture's CSS keeps below it
PANEL_HEADER_PX = 64
#: viser's "large" control panel (24 em of 16 px) and the strip the dock keeps for the 3D canvas
CONTROL_PANEL_PX, CANVAS_LEFT_PX = 384, 130


#: For tests and benchmarks: a page script that pushes ``performance.now()`` onto
#: ``window.__bg`` each time a new picture arrives in the Frame panel: a picture <img> (``alt``
#: "frame", as :func:`picture_html` makes it; not the page's logo or icons) added or given a new
#: source, two animation frames after it decoded (the frame that shows it has then been
#: produced). ``window.__src`` counts the picture <img> that arrived. Before the panel is fitted
#: to the screen it is hidden: :data:`PICTURE_SHOWN_JS` tells when a picture is on screen.
PICTURE_PROBE_JS = """
(() => {
  window.__bg = [];
  window.__src = 0;
  const seen = (im) => {
    if (!im || im.tagName !== "IMG" || !im.src || im.alt !== "frame") return;
    window.__src++;
    im.decode().then(() => {
      requestAnimationFrame(() => requestAnimationFrame(() => window.__bg.push(performance.now())));
    }, () => {});
  };
  new MutationObserver((muts) => {
    for (const m of muts) {
      if (m.type === "attributes") seen(m.target);
      else for (const n of m.addedNodes)
        if (n.nodeType === 1) (n.tagName === "IMG" ? [n] : n.querySelectorAll("img")).forEach(seen);
    }
  }).observe(document, {subtree: true, childList: true, attributes: true, attributeFilter: ["src"]});
})();
"""

#: A page expression: [box width, box height, picture width, picture height] (CSS px, then the
#: picture's own px) of the largest laid-out picture <img> of the Frame panel whose picture has
#: decoded, or null while none is on screen (the panel still hidden, or nothing arrived yet).
PICTURE_SHOWN_JS = """(() => {
  const shown = [...document.querySelectorAll('img[alt="frame"]')]
    .filter((im) => im.complete && im.naturalWidth > 0 && im.clientWidth > 0 && im.clientHeight > 0)
    .sort((a, b) => b.clientWidth * b.clientHeight - a.clientWidth * a.clientHeight);
  const im = shown[0];
  return im ? [im.clientWidth, im.clientHeight, im.naturalWidth, im.naturalHeight] : null;
})()"""

#: what viser's docked control panel ("large", with its margins) takes of the window while it is
#: docked alone, CSS px (measured in chromium, viser 1.1, at 1x, 1.5x and 2x)
CONTROL_ALONE_PX = 388
#: the device-pixel ratios a measurement may give (screen scaling times browser zoom); outside,
#: the layout was still moving, and the measurement waits for the next report
RATIO_RANGE = (0.5, 4.0)
#: the usual ratios (screen scalings): a measurement within 2 % of one is taken as it
COMMON_RATIOS = (1.0, 1.1, 1.25, 1.5, 1.75, 2.0, 2.5, 3.0)
#: the canvas's size reports count as settled after this long without a change, seconds
SETTLE_S = 0.3
#: without a settled measurement by then, the panel is shown at the width of a 1x screen, seconds.
#: A settled report normally comes within half a second; on a 2-core machine whose cores the
#: browser and the server share with other work it took over 2 s, and a panel shown at the 1x
#: width then stayed too wide on a 1.5x screen: waiting (the panel hidden) costs less than that
FIT_TIMEOUT_S = 8.0


def panel_size(window: tuple[int, int], ratio: float = 1.0) -> tuple[int, int]:
    """(width, height) in CSS px for the Frame panel: the window less the control panel and a
    strip the dock keeps for the canvas. ``window`` is the canvas size a client reports at
    connect, the whole window (its first camera message comes before the control panel docks),
    in device pixels, ``ratio`` of them per CSS pixel (:func:`screen_ratio`). (0, 0): 900 x 620."""
    w, h = window
    if w <= 0 or h <= 0:
        return 900, 620
    return max(320, int(w / ratio) - CONTROL_PANEL_PX - CANVAS_LEFT_PX), max(240, int(h / ratio))


def screen_ratio(window_w_dev: int, strip_w_dev: int) -> float | None:
    """The device-pixel ratio from the window's width at connect and the canvas's once the control
    panel has docked alone, both in device pixels: the canvas is then (window - control panel) x
    ratio. Within 2 % of one of :data:`COMMON_RATIOS`, that one; None outside
    :data:`RATIO_RANGE` (the layout still moving)."""
    if window_w_dev <= 0 or strip_w_dev < 0 or strip_w_dev >= window_w_dev:
        return None
    r = (window_w_dev - strip_w_dev) / CONTROL_ALONE_PX
    if not RATIO_RANGE[0] <= r <= RATIO_RANGE[1]:
        return None
    q = min(COMMON_RATIOS, key=lambda c: abs(c - r))
    return q if abs(q - r) <= 0.02 * q else round(r, 3)


def _reported(client) -> tuple[int, int]:
    """The canvas size the client last reported, device px; (0, 0) without a report."""
    try:
        return int(client.camera.image_width), int(client.camera.image_height)
    except Exception:
        return 0, 0


def picture_html(bgr: np.ndarray, quality: int = 80) -> str:
    """The Frame panel's content: the picture as a JPEG data URL in an <img> whose box fills the
    panel (its width, and the window's height below the panel's header) and that CSS fits the
    picture into, with dark bars where the aspect ratios differ."""
    ok, jpg = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise ValueError("the picture cannot be encoded as JPEG")
    return (
        '<img alt="frame" style="display:block;width:100%;'
        f'height:calc(100vh - {PANEL_HEADER_PX + 8}px);object-fit:contain;background:#1e1e1e" '
        f'src="data:image/jpeg;base64,{base64.b64encode(jpg.tobytes()).decode("ascii")}">'
    )


def picture_aspect(panel_w: int, panel_h: int) -> float:
    """Width / height of the room for the picture inside the Frame panel."""
    return panel_w / max(1, panel_h - PANEL_HEADER_PX - 12)


def _speed_factor(s: str) -> float | None:
    return None if s == "max" else float(s.rstrip("x"))


# -- the per-tab desired state --------------------------------------------------------------------


class _Later:
    """One daemon thread that runs callables after a delay, for the panel fitting of every tab (a
    timer thread per tab and report would come and go beside the server's threads)."""

    def __init__(self):
        self._cv = threading.Condition()
        self._jobs: list = []  # heap of (when, seq, fn)
        self._seq = itertools.count()
        self._thread: threading.Thread | None = None

    def call(self, delay_s: float, fn) -> None:
        with self._cv:
            if self._thread is None:
                self._thread = threading.Thread(target=self._run, name="uavtune-panel-fit", daemon=True)
                self._thread.start()
            heapq.heappush(self._jobs, (time.monotonic() + delay_s, next(self._seq), fn))
            self._cv.notify()

    def _run(self) -> None:
        while True:
            with self._cv:
                while not self._jobs:
                    self._cv.wait()
                when = self._jobs[0][0]
                if when > time.monotonic():
                    self._cv.wait(when - time.monotonic())
                    continue
                fn = heapq.heappop(self._jobs)[2]
            try:
                fn()
            except Exception:  # noqa: BLE001  (a tab that went away meanwhile: nothing to fit)
                pass


_LATER = _Later()


class FramePanel:
    """The "Frame" panel docked on the left: ``g_picture`` (an HTML element) shows the picture.

    Sizing: the browser reports its window at connect in device pixels, not the screen's
    device-pixel ratio (screen scaling times zoom). The panel is docked hidden; once the canvas
    beside the control panel reports a settled size, :func:`screen_ratio` gives the ratio, and
    the panel is shown at the window less the control panel and the canvas strip, in CSS px
    (without a measurement within :data:`FIT_TIMEOUT_S`, at the width of a 1x screen). Measured
    in chromium at 0.9x (zoomed out), 1x, 1.35x, 1.5x, 2x and 3x and in a portrait window: the
    panel within 2 px of that width each time. Once per tab, so a panel the user drags later
    stays where it was put. :meth:`set_visible` shows or hides it (the 3D viewport)."""

    def __init__(self, ctx: TabContext):
        self.ctx = ctx
        self.window = _reported(ctx.client)  # the window at connect, device px
        self.size = panel_size(self.window)  # (width, height) of the Frame panel, CSS px (1x until measured)
        self.aspect = picture_aspect(*self.size)  # of the room for the picture in it
        self.g_frame_panel = None
        self.g_picture = None
        self._want_visible = True
        self._fitted = self.window[0] <= 0  # nothing to measure by: the size stays
        self._reports = 0  # canvas reports so far: a settle check sees whether a newer one came
        self._lock = threading.Lock()

    def build(self, d: Desired) -> None:
        from viser import Icon

        gui = self.ctx.gui
        self.g_frame_panel = gui.add_panel()
        with self.g_frame_panel.add_tab("Frame", Icon.PHOTO):
            self.g_picture = gui.add_html('<div style="padding:1em;color:#888">the first frame is on its way ...</div>')
        self.g_frame_panel.dock_left()
        self.g_frame_panel.set_width(self.size[0])
        self._want_visible = d.viewport == VIEWPORTS[0]
        self.g_frame_panel.visible = self._want_visible and self._fitted
        if self._fitted:
            return
        try:
            self.ctx.client.camera.on_update(self._on_canvas)
        except Exception:  # noqa: BLE001  (a client without a camera: shown at once)
            self._finish(None)
            return
        _LATER.call(FIT_TIMEOUT_S, lambda: self._finish(None))

    def set_visible(self, visible: bool) -> None:
        """Show or hide the panel; before it is fitted, what is asked is done once it is."""
        with self._lock:
            self._want_visible = visible
            if self._fitted and self.g_frame_panel is not None:
                self.g_frame_panel.visible = visible

    def _on_canvas(self, _camera=None) -> None:
        """A canvas report: check it once no newer one has come for :data:`SETTLE_S`."""
        with self._lock:
            if self._fitted:
                return
            self._reports += 1
            n = self._reports
        _LATER.call(SETTLE_S, lambda: self._settled(n))

    def _settled(self, n: int) -> None:
        if n != self._reports:
            return  # a newer report came: the layout was still moving
        r = screen_ratio(self.window[0], _reported(self.ctx.client)[0])
        if r is not None:
            self._finish(r)

    def _finish(self, ratio: float | None) -> None:
        """Size the panel for ``ratio`` (None: as it is) and show it if asked for; once."""
        with self._lock:
            if self._fitted:
                return
            self._fitted = True
            if ratio is not None:
                self.size = panel_size(self.window, ratio)
                self.aspect = picture_aspect(*self.size)
                self.g_frame_panel.set_width(self.size[0])
            self.g_frame_panel.visible = self._want_visible

    def close(self) -> None:
        with self._lock:
            self._fitted = True  # nothing more after the tab went away


def compose(name: str, image: np.ndarray, res_a: Any, res_b: Any, d: Desired, aspect: float) -> np.ndarray:
    """The picture of one frame as ``d`` asks for it (view, style): set A's overlay, or in compare
    mode A and B side by side, one above the other, or as a wipe. The pipeline's family draws each
    overlay (``aspect``: of the room for the picture, kept for callers that pad to it)."""
    st = overlay.Style(**d.style)
    if res_b is not None:
        st_a = overlay.Style(**{**d.style, "label": "A"})
        st_b = overlay.Style(**{**d.style, "label": "B", "side": "right" if d.layout == "wipe" else "left"})
        img_a = render(name, image, res_a, d.view, st_a)
        img_b = render(name, image, res_b, d.view, st_b)
        if d.layout == "wipe":
            pic = wipe(img_a, img_b, d.wipe)
        else:
            pic = side_by_side(img_a, img_b, above=d.layout == "one above the other")
    else:
        pic = render(name, image, res_a, d.view, st)
    return letterbox(pic, None)  # only scales a picture above 2560 px down


# -- composing pictures ----------------------------------------------------------------------------
BG = (32, 30, 28)


def letterbox(img: np.ndarray, aspect: float | None, *, max_side: int = 2560) -> np.ndarray:
    """Pad ``img`` with dark bars to the aspect ratio ``aspect`` (width / height; None: no padding),
    so a display that stretches it keeps the pixels square. Nothing is scaled up; a picture wider
    than ``max_side`` is scaled down."""
    h, w = img.shape[:2]
    if max(h, w) > max_side:
        s = max_side / max(h, w)
        img = cv2.resize(img, (max(1, int(w * s)), max(1, int(h * s))), interpolation=cv2.INTER_AREA)
        h, w = img.shape[:2]
    if not aspect or not math.isfinite(aspect) or aspect <= 0:
        return img
    if abs(w / h - aspect) < 0.01:
        return img
    if w / h > aspect:
        H = int(round(w / aspect))
        top = (H - h) // 2
        return cv2.copyMakeBorder(img, top, H - h - top, 0, 0, cv2.BORDER_CONSTANT, value=BG)
    W = int(round(h * aspect))
    left = (W - w) // 2
    return cv2.copyMakeBorder(img, 0, 0, left, W - w - left, cv2.BORDER_CONSTANT, value=BG)


def side_by_side(a: np.ndarray, b: np.ndarray, gap: int = 6, above: bool = False) -> np.ndarray:
    """A beside B (A left), or with ``above`` A above B, a dark gap between them."""
    if above:
        w = max(a.shape[1], b.shape[1])
        pad = lambda x: (
            x if x.shape[1] == w else cv2.copyMakeBorder(x, 0, 0, 0, w - x.shape[1], cv2.BORDER_CONSTANT, value=BG)
        )
        return np.vstack([pad(a), np.full((gap, w, 3), BG, np.uint8), pad(b)])
    h = max(a.shape[0], b.shape[0])
    pad = lambda x: (
        x if x.shape[0] == h else cv2.copyMakeBorder(x, 0, h - x.shape[0], 0, 0, cv2.BORDER_CONSTANT, value=BG)
    )
    sep = np.full((h, gap, 3), BG, np.uint8)
    return np.hstack([pad(a), sep, pad(b)])


def wipe(a: np.ndarray, b: np.ndarray, pos: float) -> np.ndarray:
    """A left of ``pos`` (0..1 of the width), B right of it, with a white divider."""
    out = a.copy()
    w = a.shape[1]
    x = int(round(min(1.0, max(0.0, pos)) * w))
    out[:, x:] = b[:, x:]
    cv2.line(out, (min(x, w - 1), 0), (min(x, w - 1), a.shape[0] - 1), (255, 255, 255), max(1, w // 480))
    return out
