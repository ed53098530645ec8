"""``uavtune tune``: the command around the study — the start, the trials with a progress bar, the
table of the front, the best trial as a preset (written atomically), plots as PNG, and the front
re-scored on a second source (``--validate``) to show whether the tuned set only fits the first.

The best trial is the front's lowest error (95th percentile), the median error breaking ties.
Open a study in optuna-dashboard (``pip install optuna-dashboard``, then ``optuna-dashboard
sqlite:///tune.db``) to browse every trial.
"""

from __future__ import annotations

import dataclasses
import math
import os
import sys
from pathlib import Path
from typing import Any

from uavtune.errors import UserError, check_output_path, check_outputs_apart
from uavtune.progress import Progress


def _table(rows: list[list[str]]) -> str:
    widths = [max(len(r[k]) for r in rows) for k in range(len(rows[0]))]
    return "\n".join(
        "  ".join(c.rjust(w) if k else c.ljust(w) for k, (c, w) in enumerate(zip(r, widths))) for r in rows
    )


def _fmt(v: float) -> str:
    return f"{v:.3g}" if abs(v) < 1000 else f"{v:.0f}"


#: the plots written beside a tuned preset (``--out``)
PLOT_SUFFIXES = (".pareto.png", ".history.png")


#: the largest seed the samplers take (numpy's legacy seeding: 32 bits)
MAX_SEED = 2**32 - 1


def _sqlite_file(url: str | None) -> str | None:
    """The file of an Optuna ``sqlite:///`` storage URL (an input of the run), else None."""
    if url and url.startswith("sqlite:///"):
        return url[len("sqlite:///") :] or None
    return None


def _save(fig, path: Path) -> None:
    """A plot written atomically, as the preset is (a symbolic link is followed)."""
    import io

    from uavtune.io.presets import atomic_write_bytes

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    atomic_write_bytes(Path(os.path.realpath(path)), buf.getvalue(), what="plot")


def _plots(study, out: Path, unit: str, name: str = "error p95") -> list[Path]:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import optuna.visualization.matplotlib as ovm
    except ImportError:
        print("uavtune: note: no plots (matplotlib is not installed)", file=sys.stderr)
        return []
    import warnings

    written = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # optuna marks its matplotlib plots experimental
        if len(study.directions) > 1:
            ax = ovm.plot_pareto_front(study, target_names=[f"{name} ({unit})", "ms per frame"])
            ax.set_xscale("log")  # a missed frame counts as the cap: without it the front is squeezed
            path = out.with_suffix(PLOT_SUFFIXES[0])
            _save(ax.figure, path)
            written.append(path)
            ax = ovm.plot_optimization_history(study, target=lambda t: t.values[0], target_name=f"{name} ({unit})")
        else:
            ax = ovm.plot_optimization_history(study)
        path = out.with_suffix(PLOT_SUFFIXES[1])
        _save(ax.figure, path)
        written.append(path)
    return written


def objective_name(fam) -> str:
    """What the tuner minimises for a family: the 95th percentile of the per-frame error, or 100 - F1
    for a family that finds objects."""
    return "100 - F1" if fam.frame_counts is not None else "error p95"


def trial_error(user_attrs: dict) -> float:
    """A finished trial's objective (studies stored before ``error`` was written have ``error_p95``)."""
    return user_attrs.get("error", user_attrs["error_p95"])


def tune_command(a) -> int:
    from uavtune.families import family_for
    from uavtune.io.presets import save_preset
    from uavtune.session import Inputs, build_session
    from uavtune.tune.objective import Evaluator, find_truth
    from uavtune.tune.space import choose, tidy_all
    from uavtune.tune.study import OBJECTIVES, Spec, front, run, study_name

    if a.trials < 1:
        raise UserError(f"--trials {a.trials}: expected 1 or more")
    if a.jobs < 1:
        raise UserError(f"--jobs {a.jobs}: expected 1 or more worker processes")
    if a.objective not in OBJECTIVES:
        raise UserError(f"--objective {a.objective}: expected one of {', '.join(OBJECTIVES)}")
    if a.timeout is not None and not a.timeout > 0:
        raise UserError(f"--timeout {a.timeout}: expected seconds > 0")
    if a.seed is not None and not 0 <= a.seed <= MAX_SEED - a.jobs:  # worker k seeds its sampler with seed + 1 + k
        raise UserError(f"--seed {a.seed}: expected an integer in [0, {MAX_SEED - a.jobs}]")
    if a.max_frames < 0:
        raise UserError(f"--max-frames {a.max_frames}: expected 1 or more frames per trial, or 0 for every frame")
    if a.params is not None and not a.params.strip(" ,"):
        raise UserError("--params '': expected parameter names (a,b,...); leave it out to search all")
    if a.params and a.stage:
        raise UserError("--params and --stage: give one of them (the parameters, or a stage's)")
    out = check_output_path(a.out, "--out") if a.out is not None else None
    plots = {}
    if out is not None:
        for suffix in PLOT_SUFFIXES:
            plots[f"--out's plot {suffix}"] = check_output_path(out.with_suffix(suffix), "--out's plot")
    inputs = Inputs.from_args(a)
    sess = build_session(inputs)
    sess.source.close()
    fam = family_for(sess.pipeline_name)
    if fam.frame_error is None:
        raise UserError(f"pipeline {sess.pipeline_name}: no tuning objective for its family ({fam.name})")
    check_outputs_apart(
        {"--out": out, **plots},
        {**sess.input_files(), "truth": a.truth, "validation source": a.validate},
        made={"study": _sqlite_file(a.study)},  # read and written, made by the first run
    )
    find_truth(a.source, a.truth, fam)  # fails early, with what truth is needed
    vinputs = None
    if a.validate:  # checked before the study runs: a typo must not cost the whole search
        vinputs = dataclasses.replace(inputs, source=a.validate, pipeline=sess.pipeline_name)
        build_session(vinputs).source.close()
        find_truth(a.validate, None, fam)
    ps = sess.pipeline_cls.param_set()
    names = [n.strip() for n in a.params.split(",") if n.strip()] if a.params else None
    params = choose(ps, names, a.stage)
    spec = Spec(
        inputs=inputs,
        truth=a.truth,
        names=tuple(p.name for p in params),
        start=tuple(sorted(sess.params.items())),
        objective=a.objective,
        storage=a.study,
        study_name=a.study_name or study_name(sess.pipeline_name, a.source, a.objective, tuple(p.name for p in params)),
        max_frames=a.max_frames,
    )
    print(
        f"tuning {sess.pipeline_name} on {a.source}: {len(params)} parameters "
        f"({', '.join(spec.names)}), {a.trials} trials, study {spec.study_name!r} in {a.study}",
        file=sys.stderr,
    )
    bar = Progress(a.trials, label="trials", enabled=None if not a.quiet else False)
    try:
        study = run(spec, a.trials, a.timeout, a.seed, a.jobs, progress=bar.update)
    finally:
        bar.close()
    best_trials = front(study)
    if not best_trials:
        raise UserError("no trial finished (every combination was refused or pruned)")
    start = next((t for t in study.trials if t.number == 0), None)
    counts = fam.frame_counts is not None  # a family that finds objects: 100 - F1, recall, precision
    name = objective_name(fam)
    if counts:
        header = ["trial", f"{name} ({fam.error_unit})", "recall", "precision", "ms/frame"]
    else:
        header = ["trial", f"error median ({fam.error_unit})", "error p95", "coverage", "ms/frame"]

    def cells(tag: str, u: dict) -> list[str]:
        if counts:
            pr = [f"{u[k]:.1%}" if k in u else "-" for k in ("recall", "precision")]
            return [tag, _fmt(trial_error(u)), *pr, _fmt(u["ms_per_frame"])]
        return [tag, _fmt(u["error_median"]), _fmt(u["error_p95"]), f"{u['coverage']:.0%}", _fmt(u["ms_per_frame"])]

    rows = [header]
    shown = ([start] if start is not None and start not in best_trials else []) + best_trials
    for t in shown:
        if "error_p95" not in t.user_attrs:
            continue
        rows.append(cells(f"{t.number}" + (" (start)" if t.number == 0 else ""), t.user_attrs))
    print(("Pareto front" if a.objective == "pareto" else "best trials") + f" of {len(study.trials)} trials:")
    print(_table(rows))
    best = min(best_trials, key=lambda t: (trial_error(t.user_attrs), t.user_attrs["error_median"]))
    best_params = {**dict(spec.start), **tidy_all(ps, best.params)}
    print(f"best: trial {best.number}: " + ", ".join(f"{k}={v}" for k, v in sorted(tidy_all(ps, best.params).items())))
    if a.validate:
        vsess = build_session(vinputs)
        ev = Evaluator(vsess, find_truth(a.validate, None, fam), a.max_frames)
        vrows = [header]
        for t in shown:
            s = ev.evaluate({**dict(spec.start), **tidy_all(ps, t.params)})
            u = {k: v for k, v in s.as_dict().items() if not math.isnan(v)}
            vrows.append(cells(f"{t.number}" + (" (start)" if t.number == 0 else ""), u))
        print(f"re-scored on {a.validate}:")
        print(_table(vrows))
    if out is not None:
        note = (
            f"tuned on {a.source}: trial {best.number} of study {spec.study_name}, {name} "
            f"{_fmt(trial_error(best.user_attrs))} {fam.error_unit}"
        )
        save_preset(out, sess.pipeline_name, best_params, note)
        written = _plots(study, out, fam.error_unit, name)
        print(f"preset: {out}" + "".join(f"; plot: {p}" for p in written), file=sys.stderr)
    return 0


def add_parser(sub) -> Any:
    from uavtune.tune.objective import DEFAULT_MAX_FRAMES

    tu = sub.add_parser("tune", help="search the parameters against the source's truth (Optuna)")
    tu.add_argument("source", help="a source with truth: sample:NAME, a generated flight, or any with --truth")
    tu.add_argument("--pipeline", metavar="N")
    tu.add_argument("--preset", metavar="F", help="the start (trial 0); default: the declared defaults")
    tu.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    tu.add_argument("--params", metavar="a,b", help="the parameters to search (default: every searchable one)")
    tu.add_argument("--stage", metavar="S", help="search the parameters of one stage")
    tu.add_argument("--objective", default="pareto", help="pareto (error and ms/frame) or error (pruned)")
    tu.add_argument("--trials", type=int, default=40)
    tu.add_argument("--timeout", type=float, metavar="S", help="stop starting trials after S seconds")
    tu.add_argument("--seed", type=int, default=None, help="the sampler's seed (reproducible studies)")
    tu.add_argument("--jobs", type=int, default=1, metavar="K", help="worker processes sharing the study")
    tu.add_argument(
        "--study", default="sqlite:///tune.db", metavar="URL", help="Optuna storage (default: tune.db here)"
    )
    tu.add_argument("--study-name", metavar="NAME", help="default: pipeline, source, objective, parameters")
    tu.add_argument("--truth", metavar="F", help="a truth CSV (frame, speed_mps, ... or h00..h22)")
    tu.add_argument(
        "--max-frames",
        type=int,
        default=DEFAULT_MAX_FRAMES,
        metavar="N",
        help="frames scored per trial (spread; 0: every frame)",
    )
    tu.add_argument("--validate", metavar="SOURCE2", help="re-score the front on another source with truth")
    tu.add_argument("--out", metavar="BEST.json", help="write the best trial as a preset")
    tu.add_argument("--camera", metavar="F")
    g = tu.add_mutually_exclusive_group()
    g.add_argument("--altitude", type=float, metavar="M")
    g.add_argument("--telemetry", metavar="F")
    tu.add_argument("--fps", type=float, metavar="F")
    tu.add_argument("--quiet", action="store_true")
    return tu
