"""The Compare A/B folder: a second parameter set, B, run in its own pipeline on the same frames.

B starts as a copy of A. "B: follows A" (the default) gives B every change made to A, except for
the parameters where B holds a value of its own; "B: frozen" keeps B's values until "Copy A → B".
A line under the buttons names the parameters where B differs. "Edit parameters of: B" points the
Parameters folder's controls at set B (no second set of controls); presets load into, save and
download the set being edited. The picture shows A and B side by side, one above the other, or as
a wipe; the readouts, the plot and the 3D scene show both."""

from __future__ import annotations

from uavtune.gui.controls import checked_dropdown
from uavtune.gui.panels import bind, user
from uavtune.gui.panels.parameters import ParametersPanel
from uavtune.gui.state import B_MODES, LAYOUTS, Desired, TabContext, params_diff


class ComparePanel:
    def __init__(self, ctx: TabContext, parameters: ParametersPanel):
        self.ctx = ctx
        self.parameters = parameters

    def build(self, d: Desired) -> None:
        from viser import Icon

        gui = self.ctx.gui
        with gui.add_folder("Compare A/B", order=70, expand_by_default=False):
            self.g_compare = gui.add_checkbox(
                "Compare A/B", d.compare, hint="run a second parameter set (B) on the same frame"
            )
            self.g_layout = checked_dropdown(gui, "Layout", LAYOUTS, initial_value=d.layout)
            self.g_wipe = gui.add_slider("Wipe position", 0.0, 1.0, 0.01, d.wipe)
            self.g_editing = checked_dropdown(
                gui,
                "Edit parameters of",
                ("A", "B"),
                initial_value=d.editing,
                hint="the Parameters folder, Load and Save act on this set",
            )
            self.g_b_mode = checked_dropdown(
                gui,
                "B",
                B_MODES,
                initial_value=d.b_mode,
                hint="follows A: a change to A changes B too, except where B has a value of its own; "
                "frozen: B keeps its values until Copy A → B",
            )
            self.g_copy = gui.add_button("Copy A → B", icon=Icon.COPY)
            self.g_swap = gui.add_button("Swap A ↔ B", icon=Icon.ARROWS_EXCHANGE)
            self.g_diff = gui.add_markdown(diff_text(d.params, d.params_b))
        self._wire()

    def show_diff(self, a: dict, b: dict) -> None:
        """The line naming the parameters where B differs from A (changed only when it changes)."""
        text = diff_text(a, b)
        if self.g_diff.content != text:
            self.g_diff.content = text

    def _wire(self) -> None:
        ctx, params = self.ctx, self.parameters
        bind(ctx, self.g_compare, "compare", bool)

        bind(ctx, self.g_layout, "layout")

        bind(ctx, self.g_wipe, "wipe", float)

        bind(ctx, self.g_b_mode, "b_mode")

        @self.g_editing.on_update
        @user
        def _(e):
            v = e.target.value
            ctx.request(lambda d: setattr(d, "editing", v))
            values = ctx.read(lambda d: dict(d.edited()))
            params.set_controls(values)
            params.g_param_info.content = params.info_text(params.cls, v)

        @self.g_copy.on_click
        def _(e):
            def edit(d: Desired) -> None:
                d.params_b = dict(d.params)
                d.compare = True

            ctx.request(edit)
            self.g_compare.value = True
            if ctx.read(lambda d: d.editing) == "B":
                params.set_controls(ctx.read(lambda d: dict(d.params_b)))

        @self.g_swap.on_click
        def _(e):
            def edit(d: Desired) -> None:
                d.params, d.params_b = d.params_b, d.params

            ctx.request(edit)
            params.set_controls(ctx.read(lambda d: dict(d.edited())))


def diff_text(a: dict, b: dict) -> str:
    diff = params_diff(a, b)
    return "B is the same as A" if not diff else "B differs from A: " + ", ".join(diff)
