"""The tuning study: Optuna's TPE over the declared space, stored so it resumes and so several
worker processes (``--jobs K``) share it.

The study lives in ``--study`` (an Optuna storage URL; ``sqlite:///tune.db`` in the working folder
by default, a ``.log`` path for Optuna's journal file, or any RDB URL that workers on several
machines reach). Its name says what is tuned on what (pipeline, source, objective), so one file
holds the studies of several sources. The start (the preset, or the defaults) is trial 0 of a
new study, and the declared defaults trial 1 when the start differs from them. A study run again
with the same options continues: its finished trials are kept.
"""

from __future__ import annotations

import hashlib
import math
import multiprocessing
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from uavtune.errors import UserError

OBJECTIVES = ("pareto", "error")


@dataclass(frozen=True)
class Spec:
    """Everything a worker process needs to run trials (picklable)."""

    inputs: Any  # uavtune.session.Inputs of the source
    truth: str | None
    names: tuple[str, ...]  # the searched parameters
    start: tuple[tuple[str, Any], ...]  # the full start parameter set
    objective: str
    storage: str
    study_name: str
    max_frames: int


def _optuna():
    try:
        import optuna
    except ImportError:  # pragma: no cover - a dependency
        raise UserError("tuning needs optuna (pip install optuna)") from None
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    return optuna


def storage_for(url: str):
    optuna = _optuna()
    if url.endswith(".log") and "://" not in url:
        from optuna.storages.journal import JournalFileBackend

        return optuna.storages.JournalStorage(JournalFileBackend(url))
    sqlite = url.startswith("sqlite:///")
    kw: dict[str, Any] = {}
    if sqlite:
        folder = Path(url[len("sqlite:///") :]).parent
        if not folder.is_dir():
            raise UserError(f"--study {url}: folder {folder} does not exist")
        kw = {"engine_kwargs": {"connect_args": {"timeout": 60}}}
    try:
        storage = optuna.storages.RDBStorage(url, **kw)
    except Exception as e:  # a URL SQLAlchemy cannot use; not a database, another optuna's schema, unreadable
        first = (str(e).strip().splitlines() or [""])[0]
        raise UserError(f"--study {url}: cannot open the study storage ({type(e).__name__}: {first})") from None
    if sqlite:
        _sqlite_wal(storage)
    return storage


def _sqlite_wal(storage) -> None:
    """Write-ahead logging without a sync per write: Optuna writes every suggested value as it is
    drawn, and a sync each (tens of them per trial) was most of a trial's overhead. A crash of the
    process loses nothing committed; a power cut may lose the last trials."""
    from sqlalchemy import event

    engine = getattr(storage, "engine", None)
    if engine is None:  # pragma: no cover - another Optuna layout: keep its defaults
        return

    def pragmas(conn, _record) -> None:
        cur = conn.cursor()
        cur.execute("PRAGMA journal_mode=WAL")
        cur.execute("PRAGMA synchronous=NORMAL")
        cur.close()

    event.listen(engine, "connect", pragmas)
    engine.dispose()  # connections opened before the listener get the pragmas when reopened


def study_name(pipeline: str, source: str, objective: str, names: tuple[str, ...]) -> str:
    digest = hashlib.sha256(",".join(names).encode()).hexdigest()[:8]
    return f"{pipeline}:{Path(source).name if not source.startswith('sample:') else source}:{objective}:{digest}"


def open_study(spec: Spec, seed: int | None):
    optuna = _optuna()
    sampler = optuna.samplers.TPESampler(seed=seed, multivariate=True)
    kw: dict[str, Any] = {"storage": storage_for(spec.storage), "study_name": spec.study_name, "sampler": sampler}
    try:
        if spec.objective == "pareto":
            return optuna.create_study(directions=["minimize", "minimize"], load_if_exists=True, **kw)
        pruner = optuna.pruners.MedianPruner(n_startup_trials=5, n_warmup_steps=40)
        return optuna.create_study(direction="minimize", pruner=pruner, load_if_exists=True, **kw)
    except ValueError as e:  # e.g. an existing study of the same name with other directions
        raise UserError(f"--study {spec.storage}: {e}") from None


class Worker:
    """Runs trials of one study in this process: decodes the source once, or maps the frames the
    study's first process decoded (``frames``: the folder of :func:`~uavtune.tune.objective.save_frames`)."""

    def __init__(self, spec: Spec, frames: str | None = None):
        from uavtune.families import family_for
        from uavtune.session import build_session
        from uavtune.tune.objective import Evaluator, find_truth, load_frames

        self.spec = spec
        sess = build_session(spec.inputs)
        self.param_set = sess.pipeline_cls.param_set()
        self.params = [self.param_set.by_name[n] for n in spec.names]
        kept = load_frames(Path(frames), sess) if frames else None
        truth = find_truth(spec.inputs.source, spec.truth, family_for(sess.pipeline_name))
        self.evaluator = Evaluator(sess, truth, spec.max_frames, kept)

    def objective(self, trial):
        from uavtune.tune.space import suggest

        values = {**dict(self.spec.start), **suggest(trial, self.params)}
        report = None
        if self.spec.objective == "error":
            optuna = _optuna()

            def report(step: int, value: float) -> None:
                trial.report(value, step)
                if trial.should_prune():
                    raise optuna.TrialPruned()

        cpu0 = time.process_time()
        try:
            score = self.evaluator.evaluate(values, report)
        except UserError as e:  # a combination the pipeline refuses: a failed trial, not a crash
            trial.set_user_attr("refused", str(e))
            return (math.inf, math.inf) if self.spec.objective == "pareto" else math.inf
        for k, v in score.as_dict().items():
            if not math.isnan(v):  # recall and precision only where the family finds objects
                trial.set_user_attr(k, v)
        trial.set_user_attr("cpu_s", time.process_time() - cpu0)  # every thread of this process
        if self.spec.objective == "pareto":
            return score.error, score.ms_per_frame
        return score.error


def work(
    spec: Spec,
    n_trials: int | None,
    timeout: float | None,
    seed: int | None,
    frames: str | None = None,
    assigned: tuple[int, ...] = (),
) -> int:
    """A worker process: OpenCV on one thread, ``n_trials`` of the shared study on the frames
    mapped from ``frames`` (decoded here when None). ``assigned``: ids of trials the parent took
    from the study's queue (the enqueued start and defaults), run first and counted in ``n_trials``."""
    import cv2

    from uavtune.process import quiet_opencv

    cv2.setNumThreads(1)
    quiet_opencv()
    worker = Worker(spec, frames)
    study = open_study(spec, seed)
    for trial_id in assigned:
        _run_assigned(study, worker, trial_id)
    rest = None if n_trials is None else n_trials - len(assigned)
    if rest is None or rest > 0:
        study.optimize(worker.objective, n_trials=rest, timeout=timeout, catch=())
    return n_trials or 0


def _run_assigned(study, worker: Worker, trial_id: int) -> None:
    """One trial the parent asked for (it is RUNNING in the storage with its fixed values): scored
    here and told to the study, as ``study.optimize`` would."""
    optuna = _optuna()
    study.get_trials(deepcopy=False)  # an RDB storage's cache learns of the trials other processes made
    trial = optuna.trial.Trial(study, trial_id)
    try:
        values = worker.objective(trial)
    except optuna.TrialPruned:
        study.tell(trial, state=optuna.trial.TrialState.PRUNED)
        return
    except BaseException:
        study.tell(trial, state=optuna.trial.TrialState.FAIL)
        raise
    study.tell(trial, values)


def _enqueue_start(study, spec: Spec) -> None:
    """A new study's first trials: the start, and the declared defaults when they differ."""
    from uavtune.session import build_session
    from uavtune.tune.space import start_values

    sess = build_session(spec.inputs)
    sess.source.close()
    ps = sess.pipeline_cls.param_set()
    searched = [ps.by_name[n] for n in spec.names]
    first = start_values(searched, dict(spec.start))
    study.enqueue_trial(first)
    defaults = start_values(searched, ps.defaults())
    if defaults != first:  # the declared defaults are a known-good point: always worth one trial
        study.enqueue_trial(defaults)


def run(spec: Spec, trials: int, timeout: float | None, seed: int | None, jobs: int, progress=None):
    """Run ``trials`` more trials: in this process (``jobs`` 1, OpenCV's own threads), or in ``jobs``
    worker processes (:func:`run_workers`); returns the study."""
    study = open_study(spec, seed)
    if not study.trials:
        _enqueue_start(study, spec)
    if jobs <= 1:
        worker = Worker(spec)
        callbacks = [lambda s, t: progress()] if progress else []
        study.optimize(worker.objective, n_trials=trials, timeout=timeout, callbacks=callbacks)
        return study
    return run_workers(spec, trials, timeout, seed, jobs, progress)


def run_workers(spec: Spec, trials: int, timeout: float | None, seed: int | None, jobs: int, progress=None):
    """``trials`` more trials in ``jobs`` worker processes sharing the study, OpenCV on one thread in
    each: the frames are decoded once, here, and every worker maps them (no decoding, one copy in
    memory); each worker starts once and runs its share of the trials. ``progress()`` is called for
    every trial finished, as the storage reports them."""
    import shutil
    import tempfile
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    from uavtune.session import build_session
    from uavtune.tune.objective import decode_frames, save_frames

    study = open_study(spec, seed)
    if not study.trials:
        _enqueue_start(study, spec)
    frames = decode_frames(build_session(spec.inputs), spec.max_frames)
    folder = Path(tempfile.mkdtemp(prefix="uavtune-tune-frames-"))
    try:
        save_frames(frames, folder)
        del frames
        # the enqueued trials (the start, the defaults) are taken from the queue here and dealt to
        # the workers by id: two workers popping the same waiting trial from a shared storage would
        # both run it, and the second one's result is refused ("Cannot tell a COMPLETE trial")
        waiting = min(trials, sum(1 for t in study.get_trials(deepcopy=False) if t.state.name == "WAITING"))
        assigned = [study.ask()._trial_id for _ in range(waiting)]
        share = [trials // jobs + (1 if k < trials % jobs else 0) for k in range(jobs)]
        ids = [tuple(assigned[k::jobs]) for k in range(jobs)]
        before = _finished(study)
        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(max_workers=jobs, mp_context=ctx) as pool:
            pending = {
                pool.submit(work, spec, n, timeout, None if seed is None else seed + 1 + k, str(folder), ids[k])
                for k, n in enumerate(share)
                if n
            }
            shown = 0
            while pending:
                done, pending = wait(pending, timeout=1.0, return_when=FIRST_COMPLETED)
                for f in done:
                    f.result()
                if progress is not None:
                    n = _finished(study) - before
                    for _ in range(n - shown):
                        progress()
                    shown = max(shown, n)
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    return open_study(spec, seed)


def _finished(study) -> int:
    return sum(1 for t in study.get_trials(deepcopy=False) if t.state.is_finished())


def front(study) -> list:
    """The finished trials worth choosing from: the Pareto front (pareto), or the 5 best (error)."""
    done = [t for t in study.trials if t.state.name == "COMPLETE" and t.values and math.isfinite(t.values[0])]
    if not done:
        return []
    if len(study.directions) > 1:
        best = {t.number for t in study.best_trials}
        return sorted((t for t in done if t.number in best), key=lambda t: tuple(t.values))
    return sorted(done, key=lambda t: t.values[0])[:5]
