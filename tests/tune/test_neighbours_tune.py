"""Tuning the neighbours pipeline: its truth files, and a tiny study on a generated formation flight."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

optuna = pytest.importorskip("optuna")

from uavtune.cli import main  # noqa: E402
from uavtune.io.labels import read_box_truth  # noqa: E402
from uavtune.session import Inputs, build_session  # noqa: E402
from uavtune.synth.formation import FormationSpec, write_formation  # noqa: E402


@pytest.fixture(scope="module")
def formation(tmp_path_factory):
    d = tmp_path_factory.mktemp("tune-nb") / "flight"
    spec = FormationSpec(
        width=320, height=240, n_frames=24, n_drones=3, range_m=(4.0, 10.0), texture_px=512, texture_mpp=0.5, seed=5
    )
    write_formation(spec, d)
    return d


def test_both_truth_layouts_are_read(formation, tmp_path):
    rows = list(csv.DictReader(open(formation / "truth.csv", newline="")))
    truth = read_box_truth(formation / "truth.csv")
    assert sorted(truth) == list(range(24))
    for k in (0, 11, 23):  # the generator's boxes, counted or ignored by their visibility
        mine = [r for r in rows if int(r["frame"]) == k and r["x1"]]
        counted = [r for r in mine if r["in_frame"] == "1" and float(r["occluded"]) <= 0.5]
        assert len(truth[k]["boxes"]) == len(counted) and len(truth[k]["ignore"]) == len(mine) - len(counted)
        want = sorted([float(r[c]) for c in ("x1", "y1", "x2", "y2")] for r in counted)
        assert np.allclose(sorted(truth[k]["boxes"].tolist()), want)
    labels = tmp_path / "V_DRONE_X.csv"  # the drone videos' layout: MATLAB 1-based top-left corner
    labels.write_text("frame,x,y,w,h\n1,11,21,30,10\n2,,,,\n")
    got = read_box_truth(labels)
    assert np.allclose(got[0]["boxes"], [[9.5, 19.5, 39.5, 29.5]])  # pixel 10 (edges 10..11) is centred at 10
    assert got[1]["boxes"].shape == (0, 4)  # a frame without the drone: a track there is false
    assert read_box_truth(tmp_path / "missing.csv") == {}


def _recall_precision(d, params) -> tuple[float, float]:
    """Tracks seen against the generator's truth, counted here without the tuner: a truth box (whole
    in the image, at most half hidden) is found when a seen track's centre lies inside it grown by a
    fifth of its size."""
    sess = build_session(Inputs(source=str(d / "formation.mp4"), pipeline="neighbours", camera=str(d / "camera.json")))
    pipe = sess.make_pipeline({**sess.params, **params})
    rows = list(csv.DictReader(open(d / "truth.csv", newline="")))
    found = total = seen = 0
    for frame in sess.frames():
        res = pipe.step(frame)
        tracks = [t for t in res.tracks if t.seen]
        seen += len(tracks)
        for r in rows:
            if int(r["frame"]) != frame.index or not r["x1"] or r["in_frame"] != "1" or float(r["occluded"]) > 0.5:
                continue
            x1, y1, x2, y2 = (float(r[c]) for c in ("x1", "y1", "x2", "y2"))
            mx, my = max(0.2 * (x2 - x1), 2), max(0.2 * (y2 - y1), 2)
            total += 1
            found += any(x1 - mx <= t.u_px <= x2 + mx and y1 - my <= t.v_px <= y2 + my for t in tracks)
    return found / total, found / max(seen, 1)


def test_tiny_study_improves_on_a_very_high_confidence(formation, tmp_path):
    d = formation
    poor = tmp_path / "poor.json"
    poor.write_text(json.dumps({"schema": 1, "pipeline": "neighbours", "params": {"confidence": 0.97}}))
    best = tmp_path / "best.json"
    args = ["tune", str(d / "formation.mp4"), "--pipeline", "neighbours", "--preset", str(poor)]
    args += ["--camera", str(d / "camera.json"), "--params", "confidence,min_hits", "--trials", "5", "--seed", "0"]
    args += ["--study", f"sqlite:///{tmp_path / 'nb.db'}", "--objective", "error", "--quiet", "--out", str(best)]
    assert main(args) == 0
    tuned = json.loads(best.read_text())["params"]
    assert tuned["confidence"] < 0.9
    r0, _ = _recall_precision(d, {"confidence": 0.97})
    r1, p1 = _recall_precision(d, tuned)
    assert r0 < 0.2 and r1 > 0.6 and p1 > 0.6  # against the generator's truth, counted independently


def test_neighbours_truth_is_required(formation, tmp_path, capsys):
    lone = tmp_path / "lone"
    lone.mkdir()
    (lone / "clip.mp4").write_bytes((formation / "formation.mp4").read_bytes())
    bad = tmp_path / "bad.csv"
    bad.write_text("a,b\n1,2\n")
    base = ["tune", "--pipeline", "neighbours", "--trials", "1", "--quiet", "--study", f"sqlite:///{tmp_path}/t.db"]
    assert main([base[0], str(lone / "clip.mp4"), *base[1:]]) == 2
    assert "tuning needs ground truth per frame" in capsys.readouterr().err
    assert main([base[0], str(lone / "clip.mp4"), *base[1:], "--truth", str(bad)]) == 2
    err = capsys.readouterr().err
    assert f"--truth {bad}" in err and "frame,x,y,w,h" in err and "Traceback" not in err
