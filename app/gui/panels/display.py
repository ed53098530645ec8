"""The Display folder: what the picture shows (View: the overlay, the raw frame, or an
intermediate image of a stage with the overlay), where (Viewport: the frame, or the 3D scene),
and which overlay layers are drawn (the style of ``uavtune.families.draw``)."""

from __future__ import annotations

import uavtune.pipelines as pipelines
from uavtune.gui.controls import checked_dropdown
from uavtune.gui.panels import bind, user
from uavtune.gui.state import VIEWPORTS, Desired, TabContext


def view_options(pipeline: str) -> tuple[str, ...]:
    """The View choices of a pipeline: overlay, raw, and its declared intermediates."""
    try:
        inter = pipelines.get_pipeline(pipeline).INTERMEDIATES
    except Exception:
        inter = ()
    return ("overlay", "raw") + tuple(inter)


class DisplayPanel:
    def __init__(self, ctx: TabContext):
        self.ctx = ctx

    def build(self, d: Desired) -> None:
        gui = self.ctx.gui
        with gui.add_folder("Display", order=60, expand_by_default=False):
            self.g_view = checked_dropdown(
                gui,
                "View",
                view_options(d.pipeline),
                initial_value=d.view,
                hint="raw frame, frame with overlay, or an intermediate image of a stage (with the overlay)",
            )
            self.g_viewport = checked_dropdown(
                gui,
                "Viewport",
                VIEWPORTS,
                initial_value=d.viewport,
                hint="the frame, or a 3D scene: camera frustum over the ground "
                "at the altitude, velocity arrow in metres",
            )
            st = d.style
            self.g_style = {}
            for key, label in (
                ("points", "Tracked points"),
                ("tails", "Track tails"),
                ("lost", "Lost points"),
                ("arrow", "Velocity arrow"),
                ("regions", "Regions (edges)"),
                ("matches", "Matched pairs (edges)"),
                ("weak", "Untracked detections (neighbours)"),
                ("hud", "Text on image"),
            ):
                self.g_style[key] = gui.add_checkbox(label, bool(st[key]))
            self.g_arrow = gui.add_slider(
                "Arrow scale (px per m/s)",
                0.0,
                100.0,
                1.0,
                float(st["arrow_px_per_mps"] or 0.0),
                hint="length of the velocity arrow per m/s of speed; 0 = 2.5 % of the image height per m/s",
            )
        self._wire()

    def _wire(self) -> None:
        ctx = self.ctx
        bind(ctx, self.g_view, "view")

        bind(ctx, self.g_viewport, "viewport")

        for key, h in self.g_style.items():

            def make(key=key):
                @user
                def cb(e):
                    v = bool(e.target.value)
                    ctx.request(lambda d: d.style.__setitem__(key, v))

                return cb

            h.on_update(make())

        @self.g_arrow.on_update
        @user
        def _(e):
            v = float(e.target.value) or None
            ctx.request(lambda d: d.style.__setitem__("arrow_px_per_mps", v))
