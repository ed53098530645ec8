"""The Presets folder: load, upload, save and download the parameter set being edited.

A preset holds every parameter of the set (exact reproduction) and a note. Saving writes it
atomically into the user's presets folder and replaces an existing file only when "Overwrite" is
ticked; loading a preset of another pipeline switches the pipeline."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import uavtune.pipelines as pipelines
from uavtune.errors import UserError
from uavtune.gui.controls import checked_dropdown
from uavtune.gui.panels.parameters import ParametersPanel
from uavtune.gui.panels.pipeline import PipelinePanel
from uavtune.gui.paths import preset_name, safe_name
from uavtune.gui.state import Desired, TabContext, snapshot
from uavtune.session import app_defaults, with_default_file_params


class PresetsPanel:
    def __init__(self, ctx: TabContext, pipeline: PipelinePanel, parameters: ParametersPanel):
        self.ctx = ctx
        self.pipeline = pipeline
        self.parameters = parameters

    def build(self, d: Desired) -> None:
        from viser import Icon

        gui = self.ctx.gui
        with gui.add_folder("Presets", order=80, expand_by_default=False):
            self.g_preset = checked_dropdown(
                gui, "Preset", _preset_options(), hint="your saved presets and the shipped ones"
            )
            self.g_load = gui.add_button(
                "Load preset", icon=Icon.FOLDER_OPEN, hint="into the set being edited (A unless Compare says B)"
            )
            self.g_preset_upload = gui.add_upload_button(
                "Upload preset", icon=Icon.UPLOAD, mime_type="application/json"
            )
            self.g_name = gui.add_text("Name", "my-preset", hint="file name in your presets folder (.json is added)")
            self.g_note = gui.add_text("Note", "", hint="what this preset is for (saved in the file)")
            self.g_overwrite = gui.add_checkbox("Overwrite", False, hint="replace a preset of the same name")
            self.g_save = gui.add_button("Save preset", icon=Icon.DEVICE_FLOPPY)
            self.g_download = gui.add_button("Download preset", icon=Icon.DOWNLOAD)
            self.g_preset_info = gui.add_markdown("")
        self._wire()

    def _wire(self) -> None:
        self.g_load.on_click(lambda e: self.load_file())
        self.g_save.on_click(lambda e: self.save())
        self.g_download.on_click(lambda e: self.download(e.client))

        @self.g_preset_upload.on_upload
        def _(e):
            from uavtune.io.presets import parse_preset

            f = e.target.value
            limit = min(self.ctx.max_upload, MAX_PRESET_BYTES)
            if len(f.content) > limit:
                self.error(f"{f.name}: {_size(len(f.content))} is over the upload limit for a preset ({_size(limit)})")
                return
            try:
                pr = parse_preset(f.content.decode("utf-8"), where=safe_name(f.name, default="preset"))
            except UnicodeDecodeError:
                self.error(f"{f.name}: not a text file (expected a JSON preset)")
                return
            except UserError as err:
                self.error(str(err))
                return
            self.apply(pr, f.name)

    def error(self, msg: str) -> None:
        self.ctx.notify("preset", msg, error=True)
        self.g_preset_info.content = f"**error:** {msg}"

    def apply(self, pr, label: str) -> None:
        cls = pipelines.get_pipeline(pr.pipeline)
        values = with_default_file_params(pr.pipeline, cls.param_set().resolve(pr.params), explicit=pr.params)
        try:  # a preset's files are opened under the same policy as the paths typed in the browser
            for p in cls.PARAMS:
                if p.kind == "file" and values.get(p.name):
                    values[p.name] = str(
                        self.ctx.policy.check(str(values[p.name]), what=f"{p.name} file", field=p.name)
                    )
        except UserError as err:
            self.error(f"{Path(label).name}: {err}")
            return
        d = self.ctx.read(snapshot)
        if pr.pipeline != d.pipeline:
            if d.editing == "B":
                self.pipeline.switch(pr.pipeline, params=app_defaults(pr.pipeline), params_b=values)
            else:
                self.pipeline.switch(pr.pipeline, params=values, params_b=values)
        else:

            def edit(d: Desired) -> None:
                if d.pipeline == pr.pipeline:
                    d.edited().clear()
                    d.edited().update(values)

            self.ctx.request(edit)
            self.parameters.set_controls(values)
        note = f" — {pr.note}" if pr.note else ""
        self.g_preset_info.content = f"loaded **{Path(label).name}** into {d.editing}{note}"

    def load_file(self) -> None:
        from uavtune.io.presets import find_preset, load_preset

        name = self.g_preset.value
        if not name or name == "(none)":
            self.error("no preset to load (no saved or shipped presets)")
            return
        path = find_preset(name)
        if path is None:
            self.error(f"preset {name} is no longer there")
            return
        try:
            pr = load_preset(path)
        except UserError as err:
            self.error(str(err))
            return
        self.apply(pr, name)

    def current(self) -> tuple[str, dict[str, Any], str, str]:
        d = self.ctx.read(snapshot)
        return d.pipeline, dict(d.edited()), self.g_note.value, d.editing

    def save(self) -> None:
        from uavtune.io.presets import save_preset
        from uavtune.resources import user_presets_dir

        folder = user_presets_dir()
        try:
            name = preset_name(self.g_name.value)
        except UserError as err:
            self.error(str(err))
            return
        path = folder / name
        if path.exists() and not self.g_overwrite.value:
            self.error(f"preset {name} exists: pick another name or tick Overwrite")
            return
        pipe, params, note, which = self.current()
        try:
            folder.mkdir(parents=True, exist_ok=True)
            save_preset(path, pipe, params, note)
        except (UserError, OSError) as err:
            self.error(str(err))
            return
        self.g_preset.options = _preset_options()
        self.g_preset.value = name
        self.g_preset_info.content = f"saved set {which} as `{name}` in your presets ({folder})"
        self.ctx.notify("preset saved", str(path))

    def download(self, client) -> None:
        from uavtune.io.presets import preset_to_json

        try:
            name = preset_name(self.g_name.value)
        except UserError as err:
            self.error(str(err))
            return
        pipe, params, note, which = self.current()
        try:
            text = preset_to_json(pipe, params, note)
        except UserError as err:
            self.error(str(err))
            return
        (client or self.ctx.client).send_file_download(name, text.encode("utf-8"), save_immediately=True)
        self.g_preset_info.content = f"downloaded set {which} as `{name}`"


#: the largest preset upload (a preset is a small JSON file)
MAX_PRESET_BYTES = 1_000_000


def _size(n: int) -> str:
    return f"{n / 1e6:.1f} MB" if n >= 100_000 else f"{n / 1e3:.1f} kB"


def _preset_options() -> list[str]:
    from uavtune.io.presets import list_presets

    try:
        names = [p.name for p in list_presets()]
    except UserError:
        names = []
    return names or ["(none)"]
