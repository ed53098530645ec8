"""The Tune folder: search the parameters against the source's truth while the tab stays usable.

"Start tuning" runs a study (:mod:`uavtune.tune.study`) in a worker process, never in the GUI's
threads, starting from set A; the study is stored in the user folder (``studies/workbench.db``),
one study per start. A poller reads the stored trials once a second and shows the progress, the
best so far, and a plot of every finished trial's error beside the best so far. The dropdown
lists the Pareto front (or the best trials); "Apply to B" puts the chosen trial into set B and
turns Compare A/B on, so the picture shows the tuned set against the current one; save it with
the Presets folder (edit B, Save preset). "Stop" ends the worker; finished trials stay.
"""

from __future__ import annotations

import math
import multiprocessing
import threading
import time
from typing import Any

from uavtune.errors import UserError
from uavtune.gui.controls import checked_dropdown
from uavtune.gui.state import Desired, TabContext, snapshot

OBJECTIVE_LABELS = {"error and time (Pareto front)": "pareto", "error only (pruned)": "error"}
ALL_STAGES = "every stage"


#: how much lower the tuning worker's CPU priority is than the workbench's (``os.nice``): on a
#: machine with few cores the study and the tab's own pipeline want the same cores; a slider
#: change must not wait behind a trial, while a trial may wait a few milliseconds behind a slider
#: change. The niced worker still takes every core the tab leaves idle (OpenCV keeps its own
#: threads), so an idle tab tunes at full speed; only while the picture is being recomputed does
#: the study yield. Measured with ``python -m uavtune.benchmarks.gui_latency --tuning``.
TUNE_NICE = 10


def _tune_process(spec, trials: int, seed: int | None, errors) -> None:  # runs in the worker process
    """Run the study; a failure ends it with one line on ``errors`` (a queue the tab's poller reads),
    so the tab says why the study stopped instead of showing a study that simply has no trials."""
    import os

    from uavtune.tune.study import run

    try:
        os.nice(TUNE_NICE)
    except (AttributeError, OSError):  # no os.nice (Windows), or refused: run at the tab's priority
        pass
    try:
        run(spec, trials, None, seed, 1)
    except UserError as err:
        errors.put(str(err))
    except Exception as err:  # a trial that raised: optuna marks it failed and ends the study with it
        errors.put(f"{type(err).__name__}: {err}".splitlines()[0])
        raise  # and the traceback goes to the workbench's log


class TunePanel:
    def __init__(self, ctx: TabContext, compare):
        self.ctx = ctx
        self.compare = compare
        self.proc: multiprocessing.process.BaseProcess | None = None
        self.spec = None
        self.trials = 0
        self.front: list[dict[str, Any]] = []
        self.objective_name = "error p95"
        self._poller: threading.Thread | None = None
        self._errors = None
        self._stopped = False
        self.error: str | None = None

    def build(self, d: Desired) -> None:
        from viser import Icon, uplot

        self._uplot = uplot
        gui = self.ctx.gui
        with gui.add_folder("Tune", order=85, expand_by_default=False) as self.g_folder:
            self.g_objective = checked_dropdown(
                gui, "Objective", tuple(OBJECTIVE_LABELS), hint="what the search minimises"
            )
            self.g_trials = gui.add_number("Trials", 30, min=2, max=2000, step=1, hint="how many parameter sets to try")
            self.g_stage = checked_dropdown(
                gui, "Search", (ALL_STAGES,), hint="the parameters searched: all, or one stage"
            )
            self.g_start = gui.add_button("Start tuning", icon=Icon.PLAYER_PLAY)
            self.g_stop = gui.add_button("Stop", icon=Icon.PLAYER_STOP, disabled=True)
            self.g_status = gui.add_markdown("From set A, against the source's ground truth.")
            self.g_trial = checked_dropdown(gui, "Trial", ("(none yet)",), hint="the front: lowest error first")
            self.g_apply = gui.add_button("Apply to B", icon=Icon.ARROW_RIGHT, disabled=True)
            self.g_plot = None
        self._wire()

    def set_stages(self, stages: list[str]) -> None:
        self.g_stage.options = (ALL_STAGES, *stages)
        self.g_stage.value = ALL_STAGES

    def _wire(self) -> None:
        @self.g_start.on_click
        def _(e):
            self.start()

        @self.g_stop.on_click
        def _(e):
            self.stop()

        @self.g_apply.on_click
        def _(e):
            self.apply()

    # -- running ------------------------------------------------------------------------------
    def start(self) -> None:
        from uavtune.families import family_for
        from uavtune.resources import user_dir
        from uavtune.session import build_session
        from uavtune.tune.objective import DEFAULT_MAX_FRAMES, find_truth
        from uavtune.tune.space import choose
        from uavtune.tune.study import Spec

        if self.proc is not None and self.proc.is_alive():
            self.ctx.notify("tuning", "a study is already running in this tab")
            return
        d = self.ctx.read(snapshot)
        inputs = d.inputs()
        try:
            sess = build_session(inputs)
            sess.source.close()
            find_truth(inputs.source or "", None, family_for(sess.pipeline_name))
            ps = sess.pipeline_cls.param_set()
            stage = None if self.g_stage.value == ALL_STAGES else self.g_stage.value
            params = choose(ps, None, stage)
            start = ps.resolve(d.params)
        except UserError as err:
            self.g_status.content = f"**cannot tune:** {err}"
            self.ctx.notify("cannot tune", str(err), error=True)
            return
        folder = user_dir() / "studies"
        folder.mkdir(parents=True, exist_ok=True)
        objective = OBJECTIVE_LABELS[self.g_objective.value]
        self.spec = Spec(
            inputs=inputs,
            truth=None,
            names=tuple(p.name for p in params),
            start=tuple(sorted(start.items())),
            objective=objective,
            storage=f"sqlite:///{folder / 'workbench.db'}",
            study_name=f"workbench:{sess.pipeline_name}:{time.strftime('%Y%m%d-%H%M%S')}:{id(self):x}",
            max_frames=DEFAULT_MAX_FRAMES,
        )
        from uavtune.tune.command import objective_name
        from uavtune.tune.study import open_study

        try:
            # the storage and the study are made here, before the worker starts: a new SQLite file
            # created by the worker and read by the poller at the same moment is created twice, and
            # the second creation fails (UNIQUE constraint on its schema version)
            open_study(self.spec, None)
        except UserError as err:
            self.g_status.content = f"**cannot tune:** {err}"
            self.ctx.notify("cannot tune", str(err), error=True)
            return
        self.objective_name = objective_name(family_for(sess.pipeline_name))
        self.trials = int(self.g_trials.value)
        self.front = []
        self.error, self._stopped = None, False
        ctx = multiprocessing.get_context("spawn")
        self._errors = ctx.SimpleQueue()
        self.proc = ctx.Process(target=_tune_process, args=(self.spec, self.trials, 0, self._errors), daemon=True)
        self.proc.start()
        self.g_start.disabled, self.g_stop.disabled = True, False
        self.g_status.content = f"tuning {len(params)} parameters of {sess.pipeline_name}: starting…"
        self._poller = threading.Thread(target=self._poll_loop, name="uavtune-tune-poll", daemon=True)
        self._poller.start()

    def stop(self) -> None:
        self._stopped = True
        if self.proc is not None and self.proc.is_alive():
            self.proc.terminate()
            self.proc.join(5)
        self.g_start.disabled, self.g_stop.disabled = False, True

    def close(self) -> None:
        self.stop()

    def _poll_loop(self) -> None:
        while True:
            alive = self.proc is not None and self.proc.is_alive()
            code = None if alive or self.proc is None else self.proc.exitcode
            if code and not self._stopped and self.error is None and self._errors.empty():
                # killed without a word (out of memory, a signal): say so rather than show an empty study
                self.error = f"the tuning process ended with exit code {code}"
            try:
                self.refresh(finished=not alive)
            except Exception:  # a locked database: next second
                pass
            if not alive:
                self.g_start.disabled, self.g_stop.disabled = False, True
                if self.error:
                    self.ctx.notify("tuning stopped", self.error, error=True)
                return
            time.sleep(1.0)

    def refresh(self, finished: bool = False) -> None:
        """Read the stored study and show it (called by the poller; tests call it directly)."""
        from uavtune.tune.command import trial_error
        from uavtune.tune.study import front, open_study

        if self._errors is not None and self.error is None and not self._errors.empty():
            self.error = self._errors.get()
        try:
            study = open_study(self.spec, None)
        except UserError as err:  # the storage cannot be read: say so (the worker's own reason first)
            state = "done" if finished else "running"
            self.g_status.content = f"{state}: no trials read\n\n**the study stopped:** {self.error or err}"
            if finished and self.error is None:
                self.error = str(err)
            return
        done = [t for t in study.trials if t.state.name == "COMPLETE" and "error_p95" in t.user_attrs]
        failed = sum(1 for t in study.trials if t.state.name == "FAIL")
        best = front(study)
        self.front = [
            {
                "number": t.number,
                "params": dict(t.params),
                "error": trial_error(t.user_attrs),
                "ms_per_frame": t.user_attrs["ms_per_frame"],
                "name": self.objective_name,
            }
            for t in best
        ]
        if self.front:
            self.g_trial.options = tuple(_label(f) for f in self.front)
            self.g_trial.value = self.g_trial.options[0]
            self.g_apply.disabled = False
        state = "done" if finished else "running"
        lead = (
            f"best so far: trial {self.front[0]['number']}, {_label(self.front[0])}" if self.front else "no result yet"
        )
        status = f"{state}: {len(done)} of {self.trials} trials finished — {lead}"
        if failed:
            status += f"; {failed} failed"
        if self.error:
            status += f"\n\n**the study stopped:** {self.error}"
        self.g_status.content = status
        self._plot(done)

    def _plot(self, done) -> None:
        import numpy as np

        uplot = self._uplot
        if not done:
            return
        xs = np.array([t.number for t in done], np.float64)
        from uavtune.tune.command import trial_error

        ys = np.array([min(max(trial_error(t.user_attrs), 1e-3), 1e6) for t in done], np.float64)  # a log axis
        best = np.minimum.accumulate(ys)
        data = (xs, ys, best)
        if self.g_plot is None:
            with self.g_folder:
                self.g_plot = self.ctx.gui.add_uplot(
                    data,
                    (
                        uplot.Series(label="trial"),
                        uplot.Series(
                            label=self.objective_name, stroke="#2f6fdc", width=0, points=uplot.Series_Points(show=True)
                        ),
                        uplot.Series(label="best so far", stroke="#2a9d4b", width=2),
                    ),
                    title="error of each trial",
                    scales={"x": uplot.Scale(time=False, auto=True), "y": uplot.Scale(auto=True, distr=3)},
                    aspect=1.6,
                )
        else:
            self.g_plot.data = data

    def apply(self) -> None:
        """The chosen trial of the front into set B, and Compare A/B on."""
        label = self.g_trial.value
        chosen = next((f for f in self.front if _label(f) == label), None)
        if chosen is None:
            return
        values = chosen["params"]

        def edit(d: Desired) -> None:
            d.params_b = {**d.params, **values}
            d.compare = True

        self.ctx.request(edit)
        self.compare.g_compare.value = True
        self.g_status.content = f"trial {chosen['number']} is set B: compare it with A in the picture"


def _label(f: dict) -> str:
    e = f["error"]
    err = "no estimate" if not math.isfinite(e) else f"{f['name']} {e:.3g}"
    return f"#{f['number']}: {err}, {f['ms_per_frame']:.1f} ms/frame"
