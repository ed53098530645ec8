"""The Tune folder: a short study from the tab, in a worker process, its trials shown, one applied to B."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from tests.gui.test_workbench import _connect, bench, tiny_flight  # noqa: F401  (the tab harness and its flight)

pytest.importorskip("optuna")


def test_tune_from_the_tab_and_apply_a_trial_to_b(bench, tmp_path, monkeypatch):  # noqa: F811
    monkeypatch.setenv("UAVTUNE_HOME", str(tmp_path / "home"))
    c, app = _connect(bench, 9)
    tune = app.tune
    assert "track" in tune.g_stage.options  # the stages of the session's pipeline
    tune.g_trials.value = 3
    tune.g_stage.value = "track"
    tune.start()
    assert tune.proc is not None and tune.g_stop.disabled is False
    tune.proc.join(240)
    assert tune.proc.exitcode == 0
    tune.refresh(finished=True)
    assert tune.front and "3 of 3 trials finished" in tune.g_status.content
    assert (tmp_path / "home" / "studies" / "workbench.db").is_file()  # the study is in the user folder
    searched = set(tune.front[0]["params"])
    track = {p.name for p in app.sess.pipeline_cls.param_set().params if p.stage == "track"}
    assert searched and searched <= track  # only the chosen stage was searched
    before_a = app.worker.read(lambda d: dict(d.params))
    tune.g_trial.value = tune.g_trial.options[0]
    tune.apply()
    assert app.worker.wait_idle(30) and app.errors == []
    d = app.worker.read(lambda d: SimpleNamespace(a=dict(d.params), b=dict(d.params_b), compare=d.compare))
    assert d.compare and d.a == before_a
    assert all(d.b[k] == v for k, v in tune.front[0]["params"].items())
    assert app.last_painted["params_b"] is not None  # the picture now shows A against the tuned B


def test_tune_without_truth_says_what_is_needed(bench, tmp_path):  # noqa: F811
    c, app = _connect(bench, 10)
    clip = tmp_path / "clip.mp4"
    clip.write_bytes(open(app.sess.inputs.source, "rb").read())  # the same video, without its truth.csv
    app.ctx.request(lambda d: setattr(d, "source", str(clip)))
    assert app.worker.wait_idle(30)
    app.tune.start()
    assert app.tune.proc is None and "tuning needs ground truth" in app.tune.g_status.content


def test_a_study_that_stops_says_why_in_the_tab(bench, tmp_path, monkeypatch):  # noqa: F811
    import shutil

    from uavtune.tune.objective import TRUTH_FILE

    monkeypatch.setenv("UAVTUNE_HOME", str(tmp_path / "home"))
    c, app = _connect(bench, 11)
    src = app.sess.inputs.source
    folder = tmp_path / "copy"
    folder.mkdir()
    clip = folder / "clip.mp4"
    shutil.copy(src, clip)
    shutil.copy(Path(src).parent / TRUTH_FILE, folder / TRUTH_FILE)
    app.ctx.request(lambda d: setattr(d, "source", str(clip)))
    assert app.worker.wait_idle(30)
    app.tune.g_trials.value = 2
    app.tune.start()
    assert app.tune.proc is not None
    clip.unlink()  # gone before the worker (a fresh interpreter) opens it
    app.tune.proc.join(120)
    app.tune.refresh(finished=True)
    status = app.tune.g_status.content
    assert "done: 0 of 2 trials finished" in status
    assert "the study stopped" in status and "clip.mp4" in status, status


def test_a_study_file_that_is_not_a_database_is_named_in_the_tab(bench, tmp_path, monkeypatch):  # noqa: F811
    home = tmp_path / "home"
    (home / "studies").mkdir(parents=True)
    (home / "studies" / "workbench.db").write_bytes(np.random.default_rng(0).bytes(4096))  # not SQLite
    monkeypatch.setenv("UAVTUNE_HOME", str(home))
    c, app = _connect(bench, 12)
    app.tune.g_trials.value = 2
    app.tune.start()  # refused at once: no worker
    status = app.tune.g_status.content
    assert app.tune.proc is None and "cannot tune" in status, status
    assert "workbench.db: cannot open the study storage" in status and "file is not a database" in status


def test_the_study_exists_before_the_worker_starts(bench, tmp_path, monkeypatch):  # noqa: F811
    """The tab makes the storage and the study itself: the worker and the poller opening a new
    SQLite file at the same moment would both create its tables, and the second one fails."""
    import optuna

    monkeypatch.setenv("UAVTUNE_HOME", str(tmp_path / "home"))
    c, app = _connect(bench, 13)
    app.tune.g_trials.value = 2
    app.tune.start()
    try:
        db = tmp_path / "home" / "studies" / "workbench.db"
        assert db.is_file()  # at once: a spawned worker takes a second to import before it opens anything
        study = optuna.load_study(study_name=app.tune.spec.study_name, storage=f"sqlite:///{db}")
        assert study.study_name == app.tune.spec.study_name
    finally:
        app.tune.stop()
