"""``uavtune tune`` on a tiny generated flight with exact truth, and its search space."""

from __future__ import annotations

import json

import pytest

optuna = pytest.importorskip("optuna")

import uavtune.pipelines as pipelines  # noqa: E402
from uavtune.cli import main  # noqa: E402
from uavtune.session import Inputs, build_session  # noqa: E402
from uavtune.synth.nadir import FlightSpec, write_flight  # noqa: E402
from uavtune.tune.objective import Evaluator, find_truth  # noqa: E402
from uavtune.tune.space import choose, start_values, suggest  # noqa: E402

POOR = {"max_corners": 20, "win_size": 5, "max_level": 0, "global_init": "none", "rescue": False, "ransac_px": 20}


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    d = tmp_path_factory.mktemp("tune") / "flight"
    write_flight(
        FlightSpec(width=320, height=180, n_frames=24, speed_mps=12.0, yaw_rate_dps=10.0, seed=4),
        d,
        video=True,
        codec="mp4v",
    )
    poor = d.parent / "poor.json"
    poor.write_text(json.dumps({"schema": 1, "pipeline": "groundspeed.corners", "params": POOR}))
    return d, poor


def _score(d, params):
    sess = build_session(
        Inputs(
            source=str(d / "flight.mp4"),
            pipeline="groundspeed.corners",
            camera=str(d / "camera.json"),
            telemetry=str(d / "telemetry.csv"),
        )
    )
    return Evaluator(sess, find_truth(str(d / "flight.mp4"), None)).evaluate(params)


def test_space_follows_the_declarations():
    ps = pipelines.get_pipeline("groundspeed.corners").param_set()
    params = choose(ps)
    kinds = {p.kind for p in params}
    assert {"int", "float", "bool", "enum"} <= kinds and all(p.kind not in ("file", "str") for p in params)
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=1))
    win = ps.by_name["win_size"]
    assert win.min % 2 == 1 and win.step == 2
    for _ in range(60):
        values = suggest(study.ask(), params)
        assert values["win_size"] % 2 == 1 and win.min <= values["win_size"] <= win.max  # odd where declared so
        assert values["global_init"] in ps.by_name["global_init"].choices and isinstance(values["rescue"], bool)
        ps.validate({**ps.defaults(), **values}, partial=False)  # every suggestion is a valid set (raises if not)
    q = ps.by_name["quality_level"]
    assert q.log
    t = study.ask()
    suggest(t, [q])
    assert t.distributions["quality_level"].log  # a declaration's log scale reaches the search
    assert start_values([win], {"win_size": 22}) == {"win_size": 21}  # onto the step grid


def test_tiny_study_improves_on_a_poor_start_and_resumes(flight, tmp_path):
    d, poor = flight
    db = f"sqlite:///{tmp_path / 'tune.db'}"
    best = tmp_path / "best.json"
    args = [
        "tune",
        str(d / "flight.mp4"),
        "--pipeline",
        "groundspeed.corners",
        "--preset",
        str(poor),
        "--camera",
        str(d / "camera.json"),
        "--telemetry",
        str(d / "telemetry.csv"),
        "--study",
        db,
        "--seed",
        "0",
        "--quiet",
        "--params",
        "max_corners,win_size,max_level,global_init,rescue,ransac_px",
    ]
    assert main([*args, "--trials", "8", "--out", str(best)]) == 0
    tuned = json.loads(best.read_text())["params"]
    ps = pipelines.get_pipeline("groundspeed.corners").param_set()
    start = ps.resolve(POOR)
    s0, s1 = _score(d, start), _score(d, ps.resolve(tuned))
    assert s1.error_p95 < s0.error_p95  # against the generator's truth, scored again here
    storage = optuna.storages.RDBStorage(db)
    (summary,) = optuna.get_all_study_summaries(storage)
    first = optuna.load_study(study_name=summary.study_name, storage=storage).trials
    assert len(first) == 8 and first[0].params["max_corners"] == 20  # trial 0 is the start
    assert main([*args, "--trials", "3"]) == 0  # resumed: the finished trials stay
    again = optuna.load_study(study_name=summary.study_name, storage=storage).trials
    assert len(again) == 11 and [t.params for t in again[:8]] == [t.params for t in first]


def test_bad_input_is_one_line(flight, tmp_path, capsys):
    d, _ = flight
    lone = tmp_path / "lone"
    lone.mkdir()
    (lone / "clip.mp4").write_bytes((d / "flight.mp4").read_bytes())
    base = ["tune", "--pipeline", "groundspeed.corners", "--altitude", "40", "--trials", "1", "--quiet"]
    assert main([*base[:1], str(lone / "clip.mp4"), *base[1:], "--study", f"sqlite:///{tmp_path}/a.db"]) == 2
    assert "tuning needs ground truth per frame" in capsys.readouterr().err
    assert main(["tune", str(d / "flight.mp4"), *base[1:], "--params", "max_corners,nope"]) == 2
    assert "unknown parameter 'nope'" in capsys.readouterr().err
    assert main(["tune", str(d / "flight.mp4"), *base[1:], "--study", "sqlite:////no/such/dir/t.db"]) == 2
    err = capsys.readouterr().err
    assert "folder /no/such/dir does not exist" in err and "Traceback" not in err
    junk = tmp_path / "junk.db"
    junk.write_bytes(b"not a database, " * 256)
    before = junk.read_bytes()
    assert main(["tune", str(d / "flight.mp4"), *base[1:], "--study", f"sqlite:///{junk}"]) == 2
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err and f"{junk}: cannot open the study storage" in err.splitlines()[-1]
    assert junk.read_bytes() == before  # the user's file is left as it was


def test_workers_score_the_mapped_frames_as_decoded_ones(flight, tmp_path):
    from uavtune.tune.objective import decode_frames, load_frames, save_frames

    d, _ = flight
    inputs = Inputs(
        source=str(d / "flight.mp4"),
        pipeline="groundspeed.corners",
        camera=str(d / "camera.json"),
        telemetry=str(d / "telemetry.csv"),
    )
    truth = find_truth(inputs.source, None)
    ps = pipelines.get_pipeline("groundspeed.corners").param_set()
    params = ps.resolve(POOR)
    decoded = Evaluator(build_session(inputs), truth).evaluate(params)
    folder = tmp_path / "frames"
    folder.mkdir()
    save_frames(decode_frames(build_session(inputs)), folder)
    sess = build_session(inputs)
    mapped = Evaluator(sess, truth, frames=load_frames(folder, sess)).evaluate(params)
    assert (mapped.error_median, mapped.error_p95, mapped.coverage) == (
        decoded.error_median,
        decoded.error_p95,
        decoded.coverage,
    )


@pytest.mark.parametrize("storage", ["journal", "sqlite"])
def test_two_workers_share_one_study(flight, tmp_path, monkeypatch, storage):
    import tempfile

    d, poor = flight
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))  # where the decoded frames are kept meanwhile
    log = tmp_path / "tune.log" if storage == "journal" else f"sqlite:///{tmp_path / 'tune.db'}"
    args = ["tune", str(d / "flight.mp4"), "--pipeline", "groundspeed.corners", "--preset", str(poor)]
    args += ["--camera", str(d / "camera.json"), "--telemetry", str(d / "telemetry.csv"), "--quiet"]
    assert main([*args, "--study", str(log), "--jobs", "2", "--trials", "5", "--seed", "3"]) == 0
    from uavtune.tune.study import storage_for

    (summary,) = optuna.get_all_study_summaries(storage_for(str(log)))
    trials = optuna.load_study(study_name=summary.study_name, storage=storage_for(str(log))).trials
    assert [t.state.name for t in trials] == ["COMPLETE"] * 5 and trials[0].params["max_corners"] == 20
    from uavtune.pipelines import get_pipeline

    defaults = get_pipeline("groundspeed.corners").param_set().defaults()  # the second enqueued trial
    assert {k: trials[1].params[k] for k in ("max_corners", "win_size")} == {
        k: defaults[k] for k in ("max_corners", "win_size")
    }
    assert len({t.params["max_corners"] for t in trials}) > 2  # the rest were sampled, not repeats
    assert not list(tmp_path.glob("uavtune-tune-frames-*"))  # removed once the workers are done


@pytest.mark.parametrize("sig", ["SIGINT", "SIGKILL"])
def test_an_interrupted_study_keeps_every_finished_trial(flight, tmp_path, sig):
    import os
    import signal
    import subprocess
    import sys
    import time

    d, poor = flight
    db = f"sqlite:///{tmp_path / 'tune.db'}"
    args = ["tune", str(d / "flight.mp4"), "--pipeline", "groundspeed.corners", "--preset", str(poor)]
    args += ["--camera", str(d / "camera.json"), "--telemetry", str(d / "telemetry.csv"), "--study", db, "--quiet"]
    proc = subprocess.Popen([sys.executable, "-m", "uavtune.cli", *args, "--trials", "10000", "--seed", "1"])

    def complete() -> dict[int, tuple]:
        try:
            storage = optuna.storages.RDBStorage(db)
            (summary,) = optuna.get_all_study_summaries(storage)
            trials = optuna.load_study(study_name=summary.study_name, storage=storage).trials
        except (ValueError, KeyError, RuntimeError, optuna.exceptions.OptunaError):
            return {}
        return {t.number: (t.params, t.values) for t in trials if t.state.name == "COMPLETE"}

    def n_complete() -> int:
        """Read-only, straight from SQLite: opening the storage with Optuna while the command is still
        creating it would race the command's own schema creation."""
        import sqlite3

        try:
            with sqlite3.connect(f"file:{tmp_path / 'tune.db'}?mode=ro", uri=True, timeout=5) as con:
                return con.execute("SELECT COUNT(*) FROM trials WHERE state = 'COMPLETE'").fetchone()[0]
        except sqlite3.Error:
            return 0

    deadline = time.monotonic() + 120
    while n_complete() < 3 and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.2)
    os.kill(proc.pid, getattr(signal, sig))
    proc.wait(30)
    before = complete()
    assert len(before) >= 3
    assert main([*args, "--trials", "2"]) == 0  # resumed
    after = complete()
    assert {k: after[k] for k in before} == before and len(after) == len(before) + 2


def test_outputs_never_land_on_the_runs_inputs_and_validate_is_checked_first(flight, tmp_path, capsys):
    d, poor = flight
    video = tmp_path / "clip.mp4"
    video.write_bytes((d / "flight.mp4").read_bytes())
    truth = tmp_path / "truth.csv"
    truth.write_bytes((d / "truth.csv").read_bytes())
    preset = tmp_path / "start.json"
    preset.write_bytes(poor.read_bytes())
    db = tmp_path / "s.db"
    base = ["tune", str(video), "--pipeline", "groundspeed.corners", "--altitude", "40", "--trials", "1", "--quiet"]
    base += ["--study", f"sqlite:///{db}"]
    kept = {p: p.read_bytes() for p in (video, preset, truth)}
    for out, what, extra in (
        (video, "the source", []),
        (preset, "the preset", ["--preset", str(preset)]),
        (truth, "the truth", ["--truth", str(truth)]),
        (db, "the study", []),
    ):
        if what == "the study":
            db.write_bytes(b"")
        assert main([*base, *extra, "--out", str(out)]) == 2, what
        err = capsys.readouterr().err.strip()
        assert f"is {what} of this run" in err and len(err.splitlines()) == 1, err
        db.unlink(missing_ok=True)
    # the plots written beside the preset (NAME.pareto.png, NAME.history.png) are outputs too
    picture = tmp_path / "best.pareto.png"
    picture.write_bytes(b"frame,speed_mps\n0,1\n")
    assert main([*base, "--truth", str(picture), "--out", str(tmp_path / "best.json")]) == 2
    err = capsys.readouterr().err.strip()
    assert "best.pareto.png: is the truth of this run" in err, err
    kept[picture] = picture.read_bytes()
    for p, b in kept.items():
        assert p.read_bytes() == b  # nothing the user had was touched
    # a second source that cannot be opened is refused before the study starts (no storage made)
    assert main([*base, "--validate", str(tmp_path / "nope.mp4")]) == 2
    assert "nope.mp4" in capsys.readouterr().err
    assert not db.exists()
    for extra, expect in (
        (["--timeout", "-5"], "--timeout -5.0: expected seconds > 0"),
        (["--max-frames", "-1"], "--max-frames -1: expected 1 or more frames per trial, or 0 for every frame"),
        (["--params", ""], "--params ''"),
        (["--params", "max_corners", "--stage", "detect"], "give one of them"),
        (["--truth", str(tmp_path / "missing.csv")], "missing.csv: file not found"),
    ):
        assert main([*base, *extra]) == 2
        err = capsys.readouterr().err.strip()
        assert expect in err and len(err.splitlines()) == 1, err


def test_max_frames_zero_scores_every_frame(flight, tmp_path):
    """``--max-frames 0`` scores every frame of the source; N scores N in runs of consecutive frames."""
    from uavtune.tune.objective import RUN, decode_frames

    d, _ = flight

    def session():
        return build_session(
            Inputs(source=str(d / "flight.mp4"), pipeline="groundspeed.corners", telemetry=str(d / "telemetry.csv"))
        )

    assert [f.index for f in decode_frames(session(), 0)] == list(range(24))
    assert [f.index for f in decode_frames(session(), RUN)] == list(range(RUN))
    args = ["tune", str(d / "flight.mp4"), "--pipeline", "groundspeed.corners", "--altitude", "40", "--quiet"]
    out = tmp_path / "best.json"
    study = f"sqlite:///{tmp_path / 'tune.db'}"
    assert main([*args, "--trials", "1", "--max-frames", "0", "--study", study, "--out", str(out)]) == 0
    assert json.loads(out.read_text())["pipeline"] == "groundspeed.corners"
