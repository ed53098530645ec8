"""The Parameters folder, generated from the pipeline's declared ``PARAMS``: a sub-folder per
stage and one control per parameter (:func:`uavtune.gui.controls.control_spec`: slider for
bounded numbers, number field for unbounded or very fine ranges, dropdown for enums, checkbox
for booleans, text for files; the hint is the help, the unit and the range). The controls act on
the set being edited (A, or B when the Compare A/B folder says so); the folder is rebuilt when
the pipeline changes. A parameter change re-runs the pipeline on the frame on screen."""

from __future__ import annotations

from typing import Any

import uavtune.pipelines as pipelines
from uavtune.errors import UserError
from uavtune.gui.controls import checked_dropdown, control_specs, value_from_control
from uavtune.gui.state import Desired, TabContext
from uavtune.pipelines.params import ParamError
from uavtune.session import app_defaults, file_switch_params


class ParametersPanel:
    """``g_param`` maps each parameter's name to its control; ``cls`` is the pipeline shown."""

    def __init__(self, ctx: TabContext):
        self.ctx = ctx
        self.g_params_folder = None
        self.g_param: dict[str, Any] = {}
        self.cls = None
        self._refused: set[str] = set()  # text parameters whose typed value was refused (notified once)

    def build(self, d: Desired) -> None:
        self.build_controls(pipelines.get_pipeline(d.pipeline), d.params, d.editing)

    def build_controls(self, cls, values: dict[str, Any], editing: str) -> None:
        """(Re)generate the Parameters folder from the pipeline's declarations."""
        gui = self.ctx.gui
        with self.ctx.lock:
            if self.g_params_folder is not None:
                self.g_params_folder.remove()
            self.g_param = {}
            self.cls = cls
            ps = cls.param_set()
            specs = control_specs(ps.params, values)
            with gui.add_folder("Parameters", order=50) as folder:
                self.g_params_folder = folder
                self.g_param_info = gui.add_markdown(self.info_text(cls, editing))
                self.g_reset = gui.add_button("Reset to defaults", hint="every parameter of the set being edited")
                stages: dict[str, list] = {}
                for sp in specs:
                    stages.setdefault(sp.stage, []).append(sp)
                for stage, items in stages.items():
                    with gui.add_folder(stage):
                        for sp in items:
                            self.g_param[sp.name] = self._add_control(sp)
            for name, h in self.g_param.items():
                h.on_update(self._param_callback(cls, ps.by_name[name]))
            self.g_reset.on_click(self._on_reset)

    def info_text(self, cls, editing: str) -> str:
        return f"editing set **{editing}** of `{cls.name}`"

    def _add_control(self, sp):
        gui = self.ctx.gui
        if sp.control == "slider":
            return gui.add_slider(sp.label, sp.min, sp.max, sp.step, sp.initial, hint=sp.hint)
        if sp.control == "number":
            return gui.add_number(sp.label, sp.initial, min=sp.min, max=sp.max, step=sp.step, hint=sp.hint)
        if sp.control == "dropdown":
            return checked_dropdown(gui, sp.label, sp.options, initial_value=sp.initial, hint=sp.hint)
        if sp.control == "checkbox":
            return gui.add_checkbox(sp.label, sp.initial, hint=sp.hint)
        return gui.add_text(sp.label, sp.initial, hint=sp.hint)

    def set_controls(self, values: dict[str, Any]) -> None:
        """Show ``values`` in the controls (programmatic: the callbacks ignore it)."""
        with self.ctx.lock:
            for name, h in self.g_param.items():
                if name in values:
                    v = values[name]
                    try:
                        h.value = "" if v is None else v
                    except Exception:
                        pass

    def _param_callback(self, cls, p):
        policy = self.ctx.policy

        def cb(event) -> None:
            if event.client is None:
                return
            try:
                v = value_from_control(p, event.target.value)
                if p.kind == "file" and v:
                    v = str(policy.check(v, what="file"))
            except (ParamError, UserError) as e:
                if p.kind == "file":  # typed a character at a time: say it quietly until it resolves
                    self.g_param_info.content = f"`{p.name}` not applied yet: {e}"
                elif p.kind == "str":  # typed too: notified once until the text is valid again
                    self.g_param_info.content = f"`{p.name}` not applied: {e}"
                    if p.name not in self._refused:
                        self._refused.add(p.name)
                        self.ctx.notify(f"{p.name}: not applied", str(e), error=True)
                else:
                    self.ctx.notify(f"{p.name}: not applied", str(e), error=True)
                return
            if p.name in self._refused:
                self._refused.discard(p.name)
                self.g_param_info.content = self.info_text(cls, self.ctx.read(lambda d: d.editing))

            def edit(d: Desired) -> None:
                if d.pipeline != cls.name:  # a control of a pipeline no longer shown
                    return
                follow = file_switch_params(cls.name, p.name, v, d.edited()) if p.kind == "file" else {}
                # e.g. another model: the default model's confidence goes with it
                d.update_edited({p.name: v, **follow})
                if follow:
                    self.set_controls(follow)

            self.ctx.request(edit)

        return cb

    def _on_reset(self, event) -> None:
        cls = self.cls
        defaults = app_defaults(cls.name)  # the declared ones, with the default model's

        def edit(d: Desired) -> None:
            if d.pipeline == cls.name:
                d.update_edited(defaults)

        self.ctx.request(edit)
        self.set_controls(defaults)
