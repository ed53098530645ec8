"""The picture: the frame with its overlay as a JPEG in an ``<img>`` of the docked "Frame" panel.

Not the 3D viewport's background: in a browser without a GPU every background update costs
several software-WebGL frames, an ``<img>`` in a docked HTML panel is on screen several times
sooner (the package docstring has the figures). Each picture is a new HTML element, so a picture
that arrives before the last one decoded never leaves the panel blank. CSS fits the picture into
the panel, so resizing the window or the panel needs nothing from the server.

- :class:`FramePanel` -- the docked panel, sized to fill the window beside the control panel
  once the screen's device-pixel ratio is measured (:func:`screen_ratio`);
- :func:`compose` -- one frame's picture: set A's overlay, or A and B side by side, one above
  the other or as a wipe;
- :func:`picture_html` -- the panel's content; :data:`PICTURE_PROBE_JS` -- a page script for the
  tests and the benchmark that records when each picture is on screen;
- :func:`letterbox`, :func:`side_by_side`, :func:`wipe` -- composing pictures.
"""

from __future__ import annotations

import base64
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
#: ``window.__bg`` each time a new picture is on screen in the Frame panel: an <img> added (or
#: given a new source) whose decoded picture is at least 64 px wide (not an icon), two animation
#: frames after it decoded (the frame that shows it has then been produced). ``window.__src``
#: counts the <img> that arrived, shown or not.
PICTURE_PROBE_JS = """
(() => {
  window.__bg = [];
  window.__src = 0;
  const seen = (im) => {
    if (!im || im.tagName !== "IMG" || !im.src) return;
    window.__src++;
    im.decode().then(() => {
      if (im.naturalWidth < 64) return;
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


#: what viser's docked control panel ("large", with its margins) takes of the window, CSS px
#: (measured in chromium, viser 1.1: the canvas strip is the window less the Frame panel and this)
CONTROL_DOCK_PX = 392
#: device-pixel ratios of real screens and desktop scalings; a measured ratio snaps to the nearest
#: within 6 %, else it is not trusted
SCREEN_RATIOS = (1.0, 1.1, 1.125, 1.25, 1.5, 1.75, 2.0, 2.25, 2.5, 3.0)
#: the canvas's size reports count as settled after this long without a change, seconds
SETTLE_S = 0.4
#: how long after connect a settled report may still size the panel, seconds
FIT_WINDOW_S = 6.0


def frame_panel_size(client) -> tuple[int, int]:
    """(width, height) in CSS px for the Frame panel on a screen of one device pixel per CSS pixel:
    the window less the control panel and a strip the dock keeps for the canvas. The canvas size
    a client reports at connect is the whole window (its first camera message comes before the
    control panel docks), in device pixels; the device-pixel ratio is not reported, so
    :class:`FramePanel` measures it once the panel has docked. Without a report: 900 x 620."""
    w, h = _reported(client)
    if w <= 0 or h <= 0:
        return 900, 620
    return max(320, w - CONTROL_PANEL_PX - CANVAS_LEFT_PX), max(240, h)


def first_width(window_w_dev: int) -> int:
    """The Frame panel's width asked for at connect, CSS px: narrow enough to fit beside the
    control panel on a screen of up to two device pixels per CSS pixel (a wider request is
    narrowed by viser, squeezing the control panel, and leaves nothing to measure the ratio by)."""
    return int(max(240, min(window_w_dev - CONTROL_PANEL_PX - CANVAS_LEFT_PX, window_w_dev / 2 - CONTROL_DOCK_PX - 50)))


def screen_ratio(window_w_dev: int, strip_w_dev: int, panel_w_css: float) -> float | None:
    """The device-pixel ratio from the window's width at connect and the canvas strip's once the
    Frame panel (``panel_w_css`` wide) and the control panel have docked, both in device pixels:
    the strip is (window - panel - control panel) x ratio. Snapped to :data:`SCREEN_RATIOS`;
    None when no real screen is near (a layout still moving, a panel the user dragged)."""
    if window_w_dev <= 0 or strip_w_dev < 0 or strip_w_dev >= window_w_dev:
        return None
    r = (window_w_dev - strip_w_dev) / (panel_w_css + CONTROL_DOCK_PX)
    q = min(SCREEN_RATIOS, key=lambda s: abs(s - r))
    return q if abs(q - r) <= 0.06 * q else None


def _reported(client) -> tuple[int, int]:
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


class FramePanel:
    """The "Frame" panel docked on the left: ``g_picture`` (an HTML element) shows the picture.

    Sizing: the panel is first asked for :func:`first_width`; once the canvas strip beside it
    reports a settled size, :func:`screen_ratio` gives the screen's device-pixel ratio and the
    panel widens to the window less the control panel and the canvas strip, in CSS px. Measured
    in chromium at 1x, 1.25x, 1.5x and 2x and in portrait windows; one adjustment per tab, within
    :data:`FIT_WINDOW_S` of connect, so a panel the user drags later stays where it was put."""

    def __init__(self, ctx: TabContext):
        self.ctx = ctx
        self.window = _reported(ctx.client)  # the window at connect, device px
        self.size = frame_panel_size(ctx.client)  # (width, height) of the Frame panel, CSS px
        self.aspect = picture_aspect(*self.size)  # of the room for the picture in it
        self.asked = self.size[0] if self.window[0] <= 0 else first_width(self.window[0])
        self.ratio: float | None = None  # the screen's device-pixel ratio, once measured
        self.g_frame_panel = None
        self.g_picture = None
        self._timer: threading.Timer | None = None
        self._done = False  # fitted, or the tab closed: no more fitting
        self._lock = threading.Lock()
        self._t0 = time.monotonic()

    def build(self, d: Desired) -> None:
        from viser import Icon

        gui = self.ctx.gui
        self.g_frame_panel = gui.add_panel()
        with self.g_frame_panel.add_tab("Frame", Icon.PHOTO):
            self.g_picture = gui.add_html('<div style="padding:1em;color:#888">the first frame is on its way ...</div>')
        self.g_frame_panel.dock_left()
        self.g_frame_panel.set_width(self.asked)
        self.g_frame_panel.visible = d.viewport == VIEWPORTS[0]
        if self.window[0] > 0 and self.g_frame_panel.visible:
            try:
                self.ctx.client.camera.on_update(self._on_canvas)
            except Exception:  # noqa: BLE001  (a client without a camera: the first width stays)
                pass

    def _on_canvas(self, _camera=None) -> None:
        """A canvas report: (re)start the settle timer, unless the panel is already fitted."""
        with self._lock:
            if self._done or time.monotonic() - self._t0 > FIT_WINDOW_S:
                return
            if self._timer is not None:
                self._timer.cancel()
            self._timer = threading.Timer(SETTLE_S, self._fit)
            self._timer.daemon = True
            self._timer.start()

    def _fit(self) -> None:
        with self._lock:
            if self._done or not self.g_frame_panel.visible:
                return
            r = screen_ratio(self.window[0], _reported(self.ctx.client)[0], self.asked)
            if r is None:
                return
            self.ratio, self._done = r, True
            w, h = self.window[0] / r, self.window[1] / r
            self.size = (int(max(320, w - CONTROL_PANEL_PX - CANVAS_LEFT_PX)), int(max(240, h)))
            self.aspect = picture_aspect(*self.size)
            if abs(self.size[0] - self.asked) > 4:
                self.g_frame_panel.set_width(self.size[0])

    def close(self) -> None:
        with self._lock:
            self._done = True
            if self._timer is not None:
                self._timer.cancel()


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
