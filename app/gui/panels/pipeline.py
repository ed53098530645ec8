"""The Pipeline folder: the pipeline (every registered one) and its other inputs, the camera and
the altitude (from telemetry, or fixed). Switching the pipeline rebuilds the Parameters folder
and the Display folder's View choices; a preset of another pipeline switches it too."""

from __future__ import annotations

from typing import Any

import uavtune.pipelines as pipelines
from uavtune.errors import UserError
from uavtune.gui.controls import checked_dropdown
from uavtune.gui.panels import bind_positive, user
from uavtune.gui.panels.display import DisplayPanel, view_options
from uavtune.gui.panels.parameters import ParametersPanel
from uavtune.gui.state import Desired, TabContext, sample_has_telemetry
from uavtune.io.telemetry import MAX_ALTITUDE_M
from uavtune.session import Session, app_defaults


class PipelinePanel:
    def __init__(self, ctx: TabContext, parameters: ParametersPanel, display: DisplayPanel):
        self.ctx = ctx
        self.parameters = parameters
        self.display = display

    def build(self, d: Desired) -> None:
        gui = self.ctx.gui
        with gui.add_folder("Pipeline", order=20):
            self.g_pipe = checked_dropdown(
                gui, "Pipeline", sorted(pipelines.REGISTRY), initial_value=d.pipeline, hint="every registered pipeline"
            )
            self.g_pipe_title = gui.add_markdown("")
            self.g_use_tel = gui.add_checkbox(
                "Altitude from telemetry",
                d.use_telemetry,
                hint="use the per-frame altitude of the telemetry (the sample's, "
                "or the file below); untick to use a fixed altitude",
            )
            self.g_alt = gui.add_number(
                "Altitude (m)",
                float(d.altitude),
                min=0.1,
                max=MAX_ALTITUDE_M,
                step=0.1,
                hint="height above ground when there is no telemetry, metres",
            )
            self.g_tel = gui.add_text(
                "Telemetry file",
                d.telemetry or "",
                hint="CSV t_s,altitude_m[,roll_deg,pitch_deg,yaw_deg] or a flight log "
                "(DJI .SRT, PX4 .ulg, ArduPilot .bin/.tlog), recognised by content; "
                "empty: the sample's, or the .SRT beside a video",
            )
            self.g_offset = gui.add_number(
                "Telemetry offset (s)",
                float(d.telemetry_offset),
                step=0.01,
                hint="the log time of the video's first frame; `uavtune run --telemetry-offset auto` estimates it",
            )
            self.g_cam = gui.add_text(
                "Camera file",
                d.camera or "",
                hint="JSON, OpenCV YAML or ROS camera_info; empty: the sample's or a 70 deg default",
            )
            self.g_apply = gui.add_button("Apply camera / telemetry")
            self.g_cam_info = gui.add_markdown("")
        self._wire()

    def _wire(self) -> None:
        ctx = self.ctx

        @self.g_pipe.on_update
        @user
        def _(e):
            self.switch(e.target.value)

        @self.g_use_tel.on_update
        @user
        def _(e):
            v = bool(e.target.value)
            ctx.request(lambda d: setattr(d, "use_telemetry", v))

        bind_positive(ctx, self.g_alt, "altitude", "altitude", "expected a height above ground > 0 m")

        @self.g_offset.on_update
        @user
        def _(e):
            try:
                v = float(e.target.value)
            except (TypeError, ValueError):
                return
            ctx.request(lambda d: setattr(d, "telemetry_offset", v))

        @self.g_apply.on_click
        def _(e):
            try:
                cam, tel = self.g_cam.value, self.g_tel.value
                cam = str(ctx.policy.check(cam, what="camera file", field="Camera file")) if cam.strip() else None
                tel = str(ctx.policy.check(tel, what="telemetry file", field="Telemetry file")) if tel.strip() else None
            except UserError as err:
                ctx.notify("camera / telemetry", str(err), error=True)
                self.g_cam_info.content = f"**error:** {err}"
                return

            def edit(d: Desired) -> None:
                d.camera = cam
                d.telemetry = tel
                if tel:
                    d.use_telemetry = True

            ctx.request(edit)
            if tel:
                self.g_use_tel.value = True

    def switch(self, name: str, params: dict[str, Any] | None = None, params_b: dict[str, Any] | None = None) -> None:
        """Run pipeline ``name`` with sets A and B (default: its defaults; B: A)."""
        cls = pipelines.get_pipeline(name)
        defaults = app_defaults(name)
        a = dict(params if params is not None else defaults)
        b = dict(params_b if params_b is not None else a)

        def edit(d: Desired) -> None:
            d.pipeline = name
            d.params = a
            d.params_b = b
            if d.view not in view_options(name):
                d.view = "overlay"

        self.ctx.request(edit)
        editing = self.ctx.read(lambda d: d.editing)
        self.parameters.build_controls(cls, b if editing == "B" else a, editing)
        with self.ctx.lock:
            self.display.g_view.options = view_options(name)
            if self.g_pipe.value != name:
                self.g_pipe.value = name

    def reset_inputs(self, has_telemetry: bool) -> None:
        """Another source: its own camera and telemetry (the fields empty)."""
        self.g_use_tel.value = has_telemetry
        self.g_cam.value = ""
        self.g_tel.value = ""

    def show_session(self, sess: Session, d: Desired) -> None:
        """What the session opened for ``d`` runs: the pipeline's title, the camera, the altitude."""
        self.g_pipe_title.content = sess.pipeline_cls.title
        needs_alt = "altitude" in sess.pipeline_cls.NEEDS
        if sess.telemetry is not None and "altitude_m" in sess.telemetry.columns:
            src = d.telemetry or ("the sample's" if sess.telemetry_origin == "the sample" else sess.telemetry.path)
            tel = "altitude from telemetry: " + src
            if sess.telemetry.kind != "csv":
                tel += f" (height {sess.telemetry.height_ref})"
        elif sess.altitude and needs_alt and not d.altitude_given:
            tel = (
                f"*speeds in m/s assume {sess.altitude:g} m above ground (a default): set the altitude, "
                "the speeds scale with it*"
            )
        elif sess.altitude and needs_alt:
            tel = f"fixed altitude {sess.altitude:g} m"
        else:
            tel = f"{sess.pipeline_name} uses no altitude"
        if sess.telemetry is not None and "altitude_m" not in sess.telemetry.columns:
            tel += f"  \ntelemetry (no height used): {d.telemetry or sess.telemetry.path}"
        cam = sess.camera_desc
        if sess.camera_default:
            cam = (
                f"*default, {sess.camera.hfov_deg:.0f} deg horizontal field of view, no distortion: "
                "set a camera file below for exact metres and angles*"
            )
        self.g_cam_info.content = f"camera: {cam}  \n{tel}"
        self.g_use_tel.disabled = not (bool(d.telemetry) or sample_has_telemetry(d.source))
        self.g_alt.disabled = (sess.telemetry is not None and "altitude_m" in sess.telemetry.columns) or not needs_alt
