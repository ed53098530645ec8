"""The ``neighbours`` pipeline end to end: registry and parameters, no-model message, the CLI with a
tiny ONNX model and --csv, the formation generator's truth against independent geometry, the §5.3
transform against the generator, the overlay, and the bundled sample."""

from __future__ import annotations

import csv
import dataclasses
import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

pytest.importorskip("onnx")
pytest.importorskip("scipy")

import uavtune.pipelines as pipelines  # noqa: E402
from tests.helpers import ROOT  # noqa: E402
from tests.pipelines.neighbours.test_detector import make_model, v5_output  # noqa: E402
from uavtune.cli import main  # noqa: E402
from uavtune.families.neighbours import (  # noqa: E402
    NEIGHBOURS_COLUMNS,
    detections_text,
    draw_neighbours,
    free_spot,
    neighbours_rows,
)
from uavtune.pipelines.base import Context, Frame, InputError  # noqa: E402
from uavtune.pipelines.neighbours import NO_MODEL, Detections, Neighbours  # noqa: E402
from uavtune.pipelines.neighbours.geometry import relative_position, world_to_observer  # noqa: E402
from uavtune.pipelines.params import ParamError  # noqa: E402
from uavtune.synth.formation import FormationRenderer, FormationSpec, read_truth, truth_rows, write_formation  # noqa: E402

TINY = FormationSpec(
    width=320,
    height=240,
    fps=10.0,
    n_frames=12,
    n_drones=3,
    range_m=(4.0, 15.0),
    texture_px=512,
    texture_mpp=0.5,
    blur_subframes=2,
    seed=3,
)


def e2e_model(path: Path, boxes_net: list[tuple], size=(160, 128)) -> Path:
    """An end-to-end model that always outputs ``boxes_net`` (x1, y1, x2, y2, score, cls)."""
    out = np.zeros((1, 300, 6), np.float32)
    for i, b in enumerate(boxes_net):
        out[0, i] = b
    return make_model(path, out, in_shape=(1, 3, size[1], size[0]))


def test_registered_with_its_parameters():
    cls = pipelines.get_pipeline("neighbours")
    ps = cls.param_set()
    for k in (
        "model",
        "classes",
        "confidence",
        "nms_iou",
        "threads",
        "tracker",
        "max_uavs",
        "gate_px",
        "lost_timeout_s",
        "object_width_m",
        "camera_yaw_deg",
        "follow_period_s",
    ):
        assert k in ps.by_name
    assert ps.by_name["model"].kind == "file" and ps.by_name["model"].extensions == (".onnx",)
    assert ps.by_name["tracker"].choices == ("kalman", "seed")


def test_no_model_is_a_clear_error(tmp_path, capsys, monkeypatch):
    # the shipped default model (samples/uav_detector.onnx) is used when no model is given;
    # without it, a one-line error says what to pass
    import uavtune.session as sess

    monkeypatch.setitem(sess.DEFAULT_FILES, ("neighbours", "model"), tmp_path / "missing.onnx")
    with pytest.raises(InputError) as e:
        Neighbours({})
    assert str(e.value) == NO_MODEL and "\n" not in NO_MODEL and "--model" in NO_MODEL
    vid = tmp_path / "v.mp4"
    w = cv2.VideoWriter(str(vid), cv2.VideoWriter_fourcc(*"mp4v"), 10.0, (64, 48))
    for _ in range(3):
        w.write(np.zeros((48, 64, 3), np.uint8))
    w.release()
    assert main(["run", str(vid), "--pipeline", "neighbours", "--quiet"]) == 2
    assert "no model: pass --model F.onnx" in capsys.readouterr().err


def test_classes_parameter():
    def det(img):
        return Detections(np.array([[10, 10, 30, 20.0]]), np.array([0.9]), np.array([4]))

    p = Neighbours({"classes": "0, 4", "min_hits": 1}, Context(extra={"detector": det}))
    assert p._classes == [0, 4]
    with pytest.raises(ParamError) as e:
        Neighbours({"classes": "aeroplane"}, Context(extra={"detector": det}))
    assert "classes" in str(e.value) and "\n" not in str(e.value)
    with pytest.raises(ParamError):
        p.set_params({"classes": "4,x"})
    res = p.step(Frame(0, 0.0, np.zeros((48, 64, 3), np.uint8)))
    assert len(res.tracks) == 1
    p.set_params({"classes": "1"})
    res = p.step(Frame(1, 0.1, np.zeros((48, 64, 3), np.uint8)))
    assert len(res.detections) == 0


def test_cli_run_with_a_model_writes_the_csv(tmp_path):
    # the model's input is 160x128 (letterbox centred, the e2e family default); the frame 320x240
    # -> scale 0.5, 160x120 placed 4 px down. A box of 20x10 network px at (70, 54) is, in frame
    # pixels (pixel-centre convention): x1 = 140 - 0.5, y1 = (54 - 4) * 2 - 0.5, 40 x 20 px.
    model = e2e_model(tmp_path / "m.onnx", [(70, 54, 90, 64, 0.9, 4), (10, 10, 14, 14, 0.8, 1)])
    vid = tmp_path / "v.mp4"
    w = cv2.VideoWriter(str(vid), cv2.VideoWriter_fourcc(*"mp4v"), 10.0, (320, 240))
    for _ in range(5):
        w.write(np.full((240, 320, 3), 80, np.uint8))
    w.release()
    cam = tmp_path / "cam.json"
    cam.write_text(json.dumps({"width": 320, "height": 240, "fx": 250.0, "fy": 250.0, "cx": 159.5, "cy": 119.5}))
    out = tmp_path / "n.csv"
    rc = main(
        [
            "run",
            str(vid),
            "--pipeline",
            "neighbours",
            "--model",
            str(model),
            "--camera",
            str(cam),
            "--set",
            "classes=4",
            "--set",
            "object_width_m=0.8",
            "--set",
            "ranging=seed",
            "--csv",
            str(out),
            "--quiet",
        ]
    )
    assert rc == 0
    rows = list(csv.reader(out.open()))
    assert rows[0] == NEIGHBOURS_COLUMNS
    # min_hits = 2 (the default): the UAV is reported from the second frame on
    assert [r[0] for r in rows[1:]] == ["1", "2", "3", "4"] and {r[2] for r in rows[1:]} == {"1"}
    r = dict(zip(rows[0], rows[3]))
    u, v, bw, bh = 139.5 + 20, 99.5 + 10, 40.0, 20.0
    assert float(r["u_px"]) == pytest.approx(u, abs=1e-3) and float(r["v_px"]) == pytest.approx(v, abs=1e-3)
    assert float(r["w_px"]) == pytest.approx(bw, abs=1e-3) and float(r["h_px"]) == pytest.approx(bh, abs=1e-3)
    d = 250.0 * 0.8 / 40.0  # eq. 4.7: 5 m
    xn, yn = (u - 159.5) / 250.0, (v - 119.5) / 250.0
    n = math.sqrt(1 + xn * xn + yn * yn)
    assert float(r["range_m"]) == pytest.approx(d, abs=1e-3)
    assert float(r["x_m"]) == pytest.approx(d / n, abs=1e-3)
    assert float(r["y_m"]) == pytest.approx(-d * xn / n, abs=1e-3)
    assert float(r["z_m"]) == pytest.approx(-d * yn / n, abs=1e-3)
    assert float(r["confidence"]) == pytest.approx(0.9, abs=1e-4)


def test_pipeline_with_a_model_param_changes_and_timings(tmp_path):
    model = e2e_model(tmp_path / "m.onnx", [(70, 54, 90, 64, 0.9, 4)])
    p = Neighbours({"model": str(model), "threads": 1, "min_hits": 1})
    res = p.step(Frame(0, 0.0, np.full((240, 320, 3), 80, np.uint8)))
    assert res.ok and len(res.seen_tracks) == 1
    for k in ("preprocess", "inference", "decode", "tracking", "localisation"):
        assert k in res.timings_ms
    assert res.follower is not None and res.follower.leader_id == 1
    assert not p.set_params({"confidence": 0.95})  # no reset for a threshold
    res = p.step(Frame(1, 0.1, np.full((240, 320, 3), 80, np.uint8)))
    assert len(res.detections) == 1 and res.seen_tracks[0].track_id == 1  # Kalman's low stage continues it
    # the result carries the threshold, so the HUD counts that box as weak (below confidence)
    assert res.confidence == pytest.approx(0.95) and (res.detections.scores < res.confidence).all()
    assert detections_text(res.detections, res.confidence) == "0 detection(s) (+1 weak)"
    assert detections_text(res.detections, 0.89) == "1 detection(s)"  # the model's score: 0.9 (float32)
    p.set_params({"low_confidence": 0.95})
    assert len(p.step(Frame(2, 0.2, np.full((240, 320, 3), 80, np.uint8))).detections) == 0
    p.set_params({"threads": 2})
    assert p.detector.threads == 2
    with pytest.raises(InputError):
        p.set_params({"input_size": 320})  # a fixed model: refused, kept
    assert p.params["input_size"] == 0 and p.detector.input_size == (160, 128)
    # class ids are checked against the model's classes (an e2e output does not say how many)
    Neighbours({"model": str(model), "classes": "99"})
    v5 = make_model(tmp_path / "v5.onnx", v5_output(np.random.default_rng(0)))
    with pytest.raises(InputError) as e:
        Neighbours({"model": str(v5), "classes": "3"})
    assert "classes 3" in str(e.value) and "3 classes" in str(e.value)


# -- the generator and the geometry ---------------------------------------------------------------------
def test_formation_truth_against_independent_geometry():
    """Truth boxes from the generator -> §4.3 with the true apparent width: range within 1 %,
    direction within 0.3 deg; and the §5.3 transform of the world positions gives the truth."""
    r = FormationRenderer(dataclasses.replace(TINY, n_frames=30))
    cam = r.camera
    errs, angs, n = [], [], 0
    for i in range(0, 30, 3):
        o = r.observer_row(i)
        for row in truth_rows(r.scene, i):
            body = np.array([row["x_m"], row["y_m"], row["z_m"]])
            q = world_to_observer(
                [row["wx_m"], row["wy_m"], row["wz_m"]],
                [o["x_m"], o["y_m"], o["z_m"]],
                o["yaw_deg"],
                o["pitch_deg"],
                o["roll_deg"],
            )
            assert np.allclose(q, body, atol=1e-9)
            if not row["in_frame"] or row["occluded"] > 0:
                continue
            rp = relative_position(cam, row["u_px"], row["v_px"], row["w_px"], row["width_m"], ranging="angular")
            errs.append(abs(rp.range_m / row["range_m"] - 1))
            angs.append(
                math.degrees(math.acos(min(1.0, rp.xyz_m @ body / np.linalg.norm(rp.xyz_m) / np.linalg.norm(body))))
            )
            n += 1
    assert n >= 10
    assert np.median(errs) < 0.01 and max(errs) < 0.03
    assert np.median(angs) < 0.3


def test_round_airframe_ranges_with_its_nominal_width_open_frames_do_not():
    """§4.3 of the CTU Prague bachelor thesis "Implementation of a computer vision algorithm for
    onboard detection of unmanned aircraft" relies on a "relatively round" UAV whose box width
    hardly depends on its yaw. With the guard ring, the nominal width (the ring's diameter, a fixed
    number) ranges truth boxes to < 1 % at any yaw; the open X/+ frame's apparent width varies with
    yaw (the +-10 % that limits fixed-width ranging for it), and the ring's diameter is the
    geometry's, not fitted."""
    from uavtune.synth.airframe import ring_radius

    ring = dataclasses.replace(TINY, n_frames=40, guard="ring", yaw_spread_deg=180.0, seed=11)
    assert ring.object_width_m == pytest.approx(2 * ring_radius(ring.arm_m, ring.prop_radius_m))
    assert ring.object_width_m > ring.arm_m + 2 * ring.prop_radius_m  # it encloses the rotors
    errs, widths = [], {"ring": [], "none": []}
    for guard in ("ring", "none"):
        spec = dataclasses.replace(ring, guard=guard)
        r = FormationRenderer(spec)
        for i in range(0, 40, 2):
            for row in truth_rows(r.scene, i):
                widths[guard].append(row["width_m"] / spec.object_width_m)
                if guard == "ring" and row["in_frame"] and row["occluded"] <= 0:
                    rp = relative_position(
                        r.camera, row["u_px"], row["v_px"], row["w_px"], spec.object_width_m, ranging="angular"
                    )
                    errs.append(abs(rp.range_m / row["range_m"] - 1))
    assert len(errs) >= 20 and np.median(errs) < 0.01 and max(errs) < 0.03
    ring_w, open_w = np.array(widths["ring"]), np.array(widths["none"])
    assert ring_w.min() > 0.97 and ring_w.max() < 1.01  # tilt <= 8 deg: cos 8 = 0.990
    assert open_w.max() / open_w.min() > 1.1  # the open frame's width follows its yaw
    with pytest.raises(ValueError, match="guard"):
        FormationSpec(guard="cage").validate()


def test_formation_renders_boxes_where_the_truth_says(tmp_path):
    spec = dataclasses.replace(TINY, noise_sigma=0.0, blur_exposure=0.0, n_drones=2, range_m=(5.0, 6.0))
    r = FormationRenderer(spec)
    img_a = r.render(4)
    assert np.array_equal(img_a, FormationRenderer(spec).render(4))  # deterministic
    bg = np.clip(
        __import__("uavtune.synth.backdrop", fromlist=["x"]).render_background(r.scene, 4 / spec.fps) + 0.5, 0, 255
    ).astype(np.uint8)
    diff = np.abs(img_a.astype(int) - bg.astype(int)).sum(2) > 6
    ys, xs = np.nonzero(diff)
    rows = [q for q in truth_rows(r.scene, 4) if q["x1"] is not None]
    assert rows
    inside = np.zeros(len(xs), bool)
    for q in rows:
        inside |= (xs >= q["x1"] - 1) & (xs <= q["x2"] + 1) & (ys >= q["y1"] - 1) & (ys <= q["y2"] + 1)
    assert inside.all()  # nothing drawn outside the truth boxes
    for q in rows:  # and each box's extremes are drawn
        m = (xs >= q["x1"] - 1) & (xs <= q["x2"] + 1) & (ys >= q["y1"] - 1) & (ys <= q["y2"] + 1)
        assert xs[m].min() <= q["x1"] + 1.5 and xs[m].max() >= q["x2"] - 1.5


def test_write_formation_files(tmp_path):
    d = write_formation(dataclasses.replace(TINY, n_frames=6), tmp_path / "f")
    for name in ("formation.mp4", "camera.json", "truth.csv", "observer.csv", "telemetry.csv", "formation.json"):
        assert (d / name).is_file()
    truth = read_truth(d / "truth.csv")
    assert sorted(truth) == list(range(6)) and all(len(v) == 3 for v in truth.values())
    cap = cv2.VideoCapture(str(d / "formation.mp4"))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 6
    meta = json.loads((d / "formation.json").read_text())
    assert meta["object_width_m"] == pytest.approx(0.45 + 2 * 0.127)
    with pytest.raises(ValueError):
        FormationSpec(pattern="zigzag").validate()


def test_pipeline_on_truth_boxes_tracks_and_locates():
    """An injected detector returning the truth boxes: ids stay stable and positions follow."""
    spec = dataclasses.replace(TINY, n_frames=20, pattern="formation", n_drones=2, range_m=(6.0, 12.0), seed=5)
    r = FormationRenderer(spec)
    cur = {}

    def det(img):
        rows = [q for q in cur["rows"] if q["x1"] is not None]
        return Detections(
            np.array([[q["x1"], q["y1"], q["x2"], q["y2"]] for q in rows]).reshape(-1, 4),
            np.full(len(rows), 0.9),
            np.zeros(len(rows), np.int64),
        )

    # the boxes are the UAVs' true extents: the range is read from them (range_from = box)
    p = Neighbours(
        {"object_width_m": spec.object_width_m, "gate_px": 40, "range_from": "box"},
        Context(camera=r.camera, extra={"detector": det}),
    )
    ids = set()
    for i in range(spec.n_frames):
        fr, cur["rows"] = r.frame(i)
        res = p.step(fr)
        ids |= {t.track_id for t in res.seen_tracks}
        rows = neighbours_rows(res)
        assert len(rows) == len(res.seen_tracks)
        for t in res.seen_tracks:
            tr = min(cur["rows"], key=lambda q: math.hypot(q["u_px"] - t.u_px, q["v_px"] - t.v_px))
            assert abs(t.range_m / tr["range_m"] - 1) < 0.3
    assert ids == {1, 2}


def test_overlay_draws_boxes_labels_and_arrow(tmp_path):
    model = e2e_model(tmp_path / "m.onnx", [(70, 54, 90, 64, 0.9, 4), (10, 10, 14, 14, 0.05, 1)])
    p = Neighbours({"model": str(model), "threads": 1, "tracker": "seed", "min_hits": 1})
    img = np.full((240, 320, 3), 80, np.uint8)
    res = p.step(Frame(0, 0.0, img))
    out = draw_neighbours(img.copy(), res)
    assert out.shape == img.shape and (out != img).any()
    # inside the track's box edge the track colour (green for id 1) is drawn
    assert (out[89:131, 139] != 80).any()
    # the follower readout is at the bottom
    assert (out[-12:] != 80).any()
    # a detection no track took is drawn only when asked for (style.weak): here one above 0.3 stays
    # untracked only if the tracker drops it, so draw a result with a made-up untracked box
    from uavtune.families.draw import Style

    res.detections = Detections(np.array([[200.0, 20.0, 240.0, 50.0]]), np.array([0.2]), np.array([0]))
    res.det_track_ids = np.array([0])
    hidden = draw_neighbours(img.copy(), res, Style(hud=False))
    shown = draw_neighbours(img.copy(), res, Style(hud=False, weak=True))
    assert (hidden[20:51, 200] == 80).all() and (shown[20:51, 200] != 80).any()
    # an empty result draws only the HUD
    from uavtune.pipelines.neighbours import NeighboursResult

    out2 = draw_neighbours(img.copy(), NeighboursResult(frame=1, t_s=0.1, width=320, height=240))
    assert (out2[60:, :] == 80).all() and (out2[:20] != 80).any()


@pytest.mark.skipif(
    not (ROOT / "samples" / "formation" / "sample.json").is_file(),
    reason="sample:formation not generated (uavtune samples --regenerate)",
)
def test_bundled_formation_sample():
    d = ROOT / "samples" / "formation"
    meta = json.loads((d / "sample.json").read_text())
    assert meta["pipeline"] == "neighbours" and (d / meta["source"]).is_file()
    assert (d / meta["source"]).stat().st_size <= 3 * 1024 * 1024
    truth = read_truth(d / meta["truth"])
    spec = FormationSpec.from_dict(meta["spec"])
    assert len(truth) == spec.n_frames
    # the stored truth is the generator's (spot check one frame)
    r = FormationRenderer(spec)
    got = truth_rows(r.scene, 37)
    for a, b in zip(got, truth[37]):
        assert a["drone_id"] == b["drone_id"]
        assert a["range_m"] == pytest.approx(b["range_m"], rel=1e-8)
    from uavtune.synth.samples import list_samples

    assert "formation" in [s["name"] for s in list_samples()]


def test_shipped_default_model_is_used_without_model(tmp_path):
    import uavtune.session as sess

    if not sess.DEFAULT_FILES[("neighbours", "model")].is_file():
        pytest.skip("the shipped model samples/uav_detector.onnx is missing")
    out = tmp_path / "n.csv"
    assert main(["run", "sample:formation", "--csv", str(out), "--quiet"]) == 0
    import csv as _csv

    rows = list(_csv.DictReader(open(out)))
    assert len(rows) > 50  # UAVs found and tracked with the default model
    assert all(float(r["range_m"]) > 0 for r in rows)


def test_a_track_the_hold_reports_under_verify_is_marked_held_and_let_go_under_verify_hold(monkeypatch):
    """One box, P(UAV) 0.95 on its first 6 detections and 0.1 after, the median at verify 0.8 held
    after 5 down to 0.5: after 12 detections (6 high, 6 low) the median is (0.95 + 0.1) / 2 = 0.525,
    under verify, and the track is reported only by the hold, marked so (drawn ``UAV 52% held``);
    after 13 (median 0.1) it is let go. Without the hold it leaves at the 12th."""
    import uavtune.families.neighbours as fam

    img = np.full((240, 320, 3), 80, np.uint8)

    def run(after: int, n: int) -> list:
        count = iter(range(n))

        def det(_img):
            p = 0.95 if next(count) < 6 else 0.1
            return Detections(np.array([[40.0, 40.0, 60.0, 52.0]]), np.array([0.9]), np.array([0]), np.array([p]))

        params = {"min_hits": 2, "verify": 0.8, "verify_stat": "median", "verify_hold_after": after, "verify_hold": 0.5}
        p = Neighbours(params, Context(extra={"detector": det}))
        return [p.step(Frame(i, i / 30, img)) for i in range(n)]

    def seen(res):
        return [(round(t.p_uav, 3), t.held) for t in res.seen_tracks]

    held, plain = run(5, 13), run(0, 13)
    assert seen(held[5]) == seen(plain[5]) == [(0.95, False)]  # passed by its median: not held
    assert seen(held[11]) == [(0.525, True)] and seen(held[12]) == []
    assert seen(plain[10]) == [(0.95, False)] and seen(plain[11]) == []
    labels = []
    monkeypatch.setattr(fam, "_text", lambda img, text, *a, **k: labels.append(text))
    fam.draw_neighbours(img.copy(), held[11])
    assert any(t.endswith("UAV 52% held") for t in labels), labels
    labels.clear()
    fam.draw_neighbours(img.copy(), held[5])
    assert any(t.endswith("UAV 95%") for t in labels), labels


def test_verify_holds_back_the_tracks_the_verifier_calls_not_a_uav(tmp_path):
    """Boxes that carry a verifier P(UAV) (an injected detector's, as the benchmark replays them):
    with verify 0.7 the box at P 0.95 is a UAV (labelled with its P), the one at P 0.2 is drawn
    as "not a UAV" and written nowhere; verify 0 reports both. A model with verify > 0 and no
    verifier file is refused in one line."""
    from uavtune.families.neighbours import not_uav_boxes

    def det(_img):
        b = np.array([[40.0, 40.0, 60.0, 52.0], [200.0, 100.0, 220.0, 112.0]])
        return Detections(b, np.array([0.9, 0.9]), np.array([0, 0]), np.array([0.95, 0.2]))

    img = np.full((240, 320, 3), 80, np.uint8)
    for verify, want in ((0.7, [50.0]), (0.0, [50.0, 210.0])):
        p = Neighbours({"min_hits": 2, "verify": verify}, Context(extra={"detector": det}))
        for i in range(3):
            res = p.step(Frame(i, i / 30, img))
        assert sorted(t.u_px for t in res.seen_tracks) == want
        if verify:
            assert res.seen_tracks[0].p_uav == pytest.approx(0.95)
            assert [(n, round(pu, 2)) for n, _, pu in not_uav_boxes(res)] == [("not a UAV", 0.2)]
            assert "verifier holds back (not a UAV: P(UAV) 0.20 under verify 0.70)" in res.note
        else:
            assert not res.rejected and all(math.isnan(t.p_uav) for t in res.seen_tracks)
    model = e2e_model(tmp_path / "m.onnx", [(70, 54, 90, 64, 0.9, 4)])
    with pytest.raises(InputError) as e:
        Neighbours({"model": str(model), "verify": 0.5})
    assert "verify = 0.5 needs a verifier" in str(e.value) and "\n" not in str(e.value)


def test_labels_of_neighbouring_boxes_are_moved_apart_and_a_free_one_stays_put():
    placed = []
    assert free_spot(placed, 100, 50, 80, 14, 480) == 50
    # two more labels where the first is (boxes side by side, their labels overlapping)
    ys = [free_spot(placed, 100 + dx, 52, 80, 14, 480) for dx in (30, 60)]
    for i, (x, y, w, h) in enumerate(placed):
        for qx, qy, qw, qh in placed[i + 1 :]:
            assert not (x < qx + qw and qx < x + w and y < qy + qh and qy < y + h)
    assert ys[0] > 50 and ys[1] > ys[0]
    # one far to the side keeps its place; at the frame's bottom edge one is not pushed out
    assert free_spot(placed, 300, 52, 80, 14, 480) == 52
    assert free_spot(placed, 100, 470, 80, 14, 480) == 470
    # drawn: two held-back tracks side by side get their labels on two rows, one alone on one
    from uavtune.families.draw import Style
    from uavtune.pipelines.neighbours import NeighboursResult

    img = np.full((240, 320, 3), 200, np.uint8)

    def label_rows(rejected):
        res = NeighboursResult(frame=0, t_s=0.0, width=320, height=240, rejected=rejected)
        out = draw_neighbours(img.copy(), res, Style(hud=False))
        rows = np.flatnonzero((out[101:, :] < 150).all(axis=2).any(axis=1))  # the labels' dark boxes
        return rows.max() - rows.min() + 1

    one = label_rows([((100.0, 80.0, 130.0, 100.0), 0.2)])
    two = label_rows([((100.0, 80.0, 130.0, 100.0), 0.2), ((115.0, 80.0, 145.0, 100.0), 0.1)])
    assert two > 1.8 * one
