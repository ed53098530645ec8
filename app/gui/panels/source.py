"""The Source folder: a bundled sample, a path (opened only where the path policy allows) or an
upload (saved to the server's private upload folder). Another source opens at frame 1, paused,
and drops the camera and telemetry files. A sample brings its own pipeline (with its parameters
and file inputs, such as the runway reference), camera, telemetry and ground truth; another
source keeps the pipeline. An image folder that names no frame rate of its own (``fps.txt``,
``source.json``) opens at :data:`~uavtune.gui.state.DEFAULT_FOLDER_FPS` with a note, and the
Frame rate field changes it (nothing is written into the folder)."""

from __future__ import annotations

import tempfile
from pathlib import Path

from uavtune.errors import UserError
from uavtune.gui.controls import checked_dropdown
from uavtune.gui.panels import STATUS_CSS, bind_positive, user
from uavtune.gui.panels.pipeline import PipelinePanel
from uavtune.gui.panels.playback import PlaybackPanel
from uavtune.gui.paths import safe_name
from uavtune.gui.state import DEFAULT_FOLDER_FPS, Desired, TabContext, gui_words, sample_has_telemetry
from uavtune.session import folder_needs_fps, sample_start

#: the Sample dropdown's entry for a source that is not a bundled sample
OTHER_SOURCE = "(path or upload)"


class SourcePanel:
    def __init__(self, ctx: TabContext, pipeline: PipelinePanel, playback: PlaybackPanel):
        self.ctx = ctx
        self.pipeline = pipeline
        self.playback = playback

    def build(self, d: Desired) -> None:
        from viser import Icon

        gui = self.ctx.gui
        samples = _sample_options()
        with gui.add_folder("Source", order=10):
            gui.add_html(f"<style>{STATUS_CSS}</style>")
            self.g_sample = checked_dropdown(
                gui,
                "Sample",
                samples + [OTHER_SOURCE],
                initial_value=d.source if d.source in samples else OTHER_SOURCE,
                hint="the bundled samples (rendered by the project, with ground truth)",
            )
            self.g_path = gui.add_text(
                "Path",
                "" if d.source.startswith("sample:") else d.source,
                hint="a video, image or image folder; only under the --allow folders, "
                "the samples and the current folder",
            )
            self.g_open = gui.add_button("Open path", icon=Icon.FOLDER_OPEN)
            self.g_upload = gui.add_upload_button(
                "Upload video or image",
                icon=Icon.UPLOAD,
                mime_type="video/*,image/*",
                hint="saved to a temporary folder on the server",
            )
            self.g_fps = gui.add_number(
                "Frame rate (fps)",
                float(d.fps or DEFAULT_FOLDER_FPS),
                min=0.0001,
                max=10000.0,
                step=0.0001,
                disabled=True,
                hint="frames per second of an image folder: the time between two images, "
                "so the speeds in m/s scale with it (a video has its own)",
            )
            self.g_src_info = gui.add_markdown("")
        self._wire()

    def _wire(self) -> None:
        ctx = self.ctx

        @self.g_sample.on_update
        @user
        def _(e):
            v = e.target.value
            if v == OTHER_SOURCE:
                return
            self.switch(v)

        bind_positive(ctx, self.g_fps, "fps", "frame rate", "expected a frame rate > 0 frames per second")

        @self.g_open.on_click
        def _(e):
            try:
                path = ctx.policy.check(
                    self.g_path.value, what="video, image or image folder", folder_ok=True, field="Path"
                )
            except UserError as err:
                self.error(str(err))
                return
            self.switch(str(path))

        @self.g_upload.on_upload
        def _(e):
            f = e.target.value
            name = safe_name(f.name, default="upload")
            if len(f.content) > ctx.max_upload:
                self.error(
                    f"{f.name}: {len(f.content) / 1e6:.1f} MB is over the upload limit of {ctx.max_upload / 1e6:g} MB "
                    "(uavtune serve --max-upload-mb MB)"
                )
                return
            folder = Path(tempfile.mkdtemp(prefix="src-", dir=ctx.upload_dir))
            path = folder / name
            try:
                path.write_bytes(f.content)
            except OSError as err:
                self.error(f"{name}: cannot be saved ({err})")
                return
            self.g_path.value = str(path)
            self.switch(str(path))

    def error(self, msg: str) -> None:
        msg = gui_words(msg)
        self.ctx.notify("source", msg, error=True)
        self.g_src_info.content = f"**error:** {msg}"

    def switch(self, spec: str) -> None:
        """Open source ``spec`` at frame 1 (its first estimate), paused, with its own camera and
        telemetry; a sample with its own pipeline and parameters too (sets A and B)."""
        has_tel = spec.startswith("sample:") and sample_has_telemetry(spec)
        try:
            start = sample_start(spec)
        except UserError as err:
            self.error(str(err))
            return
        fps = DEFAULT_FOLDER_FPS if folder_needs_fps(spec) else None

        def edit(d: Desired) -> None:
            d.source = spec
            d.frame = 1  # clamped to the source; frame 1 has an estimate
            d.playing = False
            d.camera = None
            d.telemetry = None
            d.use_telemetry = has_tel
            d.fps, d.fps_given = fps, False
            if start is not None:  # in the same request: the worker never sees the sample with the old pipeline
                d.pipeline, d.params, d.params_b = start[0], dict(start[1]), dict(start[1])

        self.ctx.request(edit)
        if start is not None:
            self.pipeline.switch(start[0], start[1], start[1])
        with self.ctx.lock:
            self.pipeline.reset_inputs(has_tel)
            self.show_source(spec)
            if fps is not None:
                self.g_fps.value = fps
        self.playback.show_play(False)

    def show_source(self, spec: str) -> None:
        self.g_sample.value = spec if spec in self.g_sample.options else OTHER_SOURCE

    def show_info(self, src, truth: bool, d: Desired) -> None:
        """The source open now (``truth``: the sample's ground truth was found); the Frame rate
        field follows it (editable for an image folder)."""
        desc = f"`{Path(src.path).name}`: {src.kind}, {src.width}×{src.height}, {len(src)} frame(s)"
        if src.fps:
            desc += f" @ {src.fps:g} fps"
        if truth:
            desc += "; ground truth available"
        if src.kind == "folder" and d.fps is not None and not d.fps_given:
            desc += (
                f"  \n*frame rate assumed {d.fps:g} fps (the folder names none): set the frame rate, "
                "the speeds in m/s scale with it*"
            )
        if src.kind == "image":
            desc += "  \n*one image: a pipeline that compares two frames (ground speed) has nothing to compare it with*"
        if src.kind == "folder":
            desc += "  \n*photos seconds apart (a survey strip): the shipped preset photo-pairs (Presets folder)*"
        self.g_src_info.content = desc
        self.g_fps.disabled = src.kind != "folder"
        if src.fps and abs(float(self.g_fps.value) - src.fps) > 1e-9:
            self.g_fps.value = float(src.fps)


def _sample_options() -> list[str]:
    try:
        from uavtune.synth.samples import list_samples

        return [f"sample:{s['name']}" for s in list_samples()]
    except Exception:
        return []
