"""Recording to Rerun: run the CLI with --csv and --rrd, read the .rrd back with
rerun.chunk.RrdReader and compare it with the CSV and the inputs.

Analytics: Rerun 0.41's viewer processes are silenced by the ``CI`` environment variable (any
value); the autouse fixture sets it for every test (writing a file from the SDK starts none)."""

from __future__ import annotations

import csv
import json
import math
import os
import urllib.request
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest

rr = pytest.importorskip("rerun")
from rerun.chunk import RrdReader  # noqa: E402

import uavtune.pipelines as pipelines  # noqa: E402
from uavtune.cli import main  # noqa: E402
from uavtune.errors import UserError  # noqa: E402
from uavtune.families import groundspeed as groundspeed_family  # noqa: E402
from uavtune.io.presets import parse_preset  # noqa: E402
from uavtune.record import columns, documents, entities, media, viewer  # noqa: E402
from uavtune.record import recorder as record  # noqa: E402

W, H, N = 320, 180, 15
ALT = 40.0


@pytest.fixture(autouse=True)
def _no_analytics(monkeypatch):
    monkeypatch.setenv("CI", "1")
    monkeypatch.delenv("FORCE_RERUN_ANALYTICS", raising=False)
    monkeypatch.delenv("UAVTUNE_RERUN_ANALYTICS", raising=False)


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    from uavtune.synth.nadir import FlightSpec, write_flight

    d = tmp_path_factory.mktemp("flight") / "fl"
    write_flight(
        FlightSpec(width=W, height=H, n_frames=N, altitude_m=ALT, speed_mps=5.0, course_deg=30.0, yaw_deg=10.0), d
    )
    return d


def _run(flight: Path, out: Path, pipeline: str, *extra: str) -> tuple[Path, Path]:
    csv_path, rrd_path = out / f"{pipeline}.csv", out / f"{pipeline}.rrd"
    rc = main(
        [
            "run",
            str(flight / "flight.mp4"),
            "--pipeline",
            pipeline,
            "--camera",
            str(flight / "camera.json"),
            "--telemetry",
            str(flight / "telemetry.csv"),
            "--csv",
            str(csv_path),
            "--rrd",
            str(rrd_path),
            "--quiet",
            *extra,
        ]
    )
    assert rc == 0
    return csv_path, rrd_path


@pytest.fixture(scope="module")
def corners_run(flight, tmp_path_factory):
    os.environ.setdefault("CI", "1")
    return _run(flight, tmp_path_factory.mktemp("out"), "groundspeed.corners", "--set", "max_corners=150")


@pytest.fixture(scope="module")
def edges_run(flight, tmp_path_factory):
    os.environ.setdefault("CI", "1")
    return _run(flight, tmp_path_factory.mktemp("out"), "groundspeed.edges")


# -- reading helpers ---------------------------------------------------------------------------------
def _py(col: pa.Array) -> list:
    if pa.types.is_duration(col.type) or pa.types.is_timestamp(col.type):
        col = col.cast(pa.int64())
    return col.to_pylist()


def load(rrd: Path) -> dict[str, dict]:
    """entity -> {"static": {component: value}, "rows": [(frame, time_ns, {component: value})]}"""
    out: dict[str, dict] = {}
    for ch in RrdReader(str(rrd)).stream():
        rb = ch.to_record_batch()
        e = out.setdefault(ch.entity_path.lstrip("/"), {"static": {}, "rows": []})
        comps = [n for n in rb.schema.names if ":" in n]
        cols = {n: _py(rb.column(n)) for n in comps}
        if ch.is_static:
            for n in comps:
                e["static"][n] = cols[n][-1]
            continue
        frames, times = _py(rb.column("frame")), _py(rb.column("time"))
        for i in range(rb.num_rows):
            e["rows"].append((frames[i], times[i], {n: cols[n][i] for n in comps}))
    for e in out.values():
        e["rows"].sort(key=lambda r: r[0])
    return out


def by_frame(entity: dict) -> dict[int, dict]:
    return {f: comps for f, _, comps in entity["rows"]}


def read_csv(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


# -- the recording ---------------------------------------------------------------------------------
def test_application_blueprint_and_entities(corners_run):
    _, rrd = corners_run
    reader = RrdReader(str(rrd))
    recs = reader.recordings()
    assert len(recs) == 1 and recs[0].application_id == "uavtune"
    assert reader.blueprints() and reader.blueprints()[0].application_id == "uavtune"
    data = load(rrd)
    for e in [
        "camera/image",
        "camera/overlay",
        "camera/overlay/velocity",
        "camera/overlay/points",
        "camera/overlay/tracks",
        "world",
        "world/camera",
        "world/velocity",
        "metrics/speed_mps",
        "metrics/quality",
        "metrics/n_points",
        "metrics/heading_deg",
        "session/preset",
        "session/camera",
        "session/recording",
    ]:
        assert e in data, f"missing entity {e}"
    assert "EncodedImage:blob" in data["camera/image"]["rows"][0][2]
    assert data["camera/image"]["rows"][0][2]["EncodedImage:media_type"] == ["image/jpeg"]
    assert "Pinhole:image_from_camera" in data["world/camera"]["static"]


def test_rows_per_timeline(corners_run):
    csv_path, rrd = corners_run
    rows = read_csv(csv_path)
    frames = [int(r["frame"]) for r in rows]
    t_ns = [round(float(r["t_s"]) * 1e9) for r in rows]
    assert len(frames) == N
    data = load(rrd)
    for e in [
        "camera/image",
        "camera/overlay/velocity",
        "world/camera",
        "world/velocity",
        "metrics/quality",
        "metrics/n_points",
    ]:
        got = data[e]["rows"]
        assert [r[0] for r in got] == frames, e
        assert np.allclose([r[1] for r in got], t_ns, atol=2e3), e  # CSV keeps 6 decimals
    with_v = [int(r["frame"]) for r in rows if r["vx_mps"] != ""]
    assert [r[0] for r in data["metrics/speed_mps"]["rows"]] == with_v
    assert [r[0] for r in data["metrics/heading_deg"]["rows"]] == with_v
    speeds = [c["Scalars:scalars"][0] for _, _, c in data["metrics/speed_mps"]["rows"]]
    assert np.allclose(speeds, [float(r["speed_mps"]) for r in rows if r["vx_mps"] != ""], atol=1e-5)


def test_velocity_arrows_equal_csv_velocity_in_pixels(corners_run, flight):
    csv_path, rrd = corners_run
    cam = json.loads((flight / "camera.json").read_text())
    f_px = 0.5 * (cam["fx"] + cam["fy"])
    settings = documents.extract_json_block(documents.read_text_document(rrd, entities.E_RECORDING_DOC))
    arrow_s = settings["arrow_seconds"]
    vel = by_frame(load(rrd)["camera/overlay/velocity"])
    n_checked = 0
    for r in read_csv(csv_path):
        comps = vel[int(r["frame"])]
        if r["vx_mps"] == "":
            assert comps["Arrows2D:vectors"] == []
            continue
        vx, vy = float(r["vx_mps"]), float(r["vy_mps"])
        # the documented formula: vector_px = v_mps * f_px / altitude_m * arrow_seconds, from (cx, cy)
        want = np.array([vx, vy]) * f_px / ALT * arrow_s
        assert np.allclose(comps["Arrows2D:vectors"], [want], atol=1e-3)
        assert np.allclose(comps["Arrows2D:origins"], [[cam["cx"], cam["cy"]]])
        assert np.allclose(columns.velocity_arrow_px(vx, vy, f_px, ALT, arrow_s), want)
        n_checked += 1
    assert n_checked >= N - 2


def test_world_velocity_in_metres(corners_run):
    csv_path, rrd = corners_run
    data = load(rrd)
    wv = by_frame(data["world/velocity"])
    arrow_s = documents.extract_json_block(documents.read_text_document(rrd, entities.E_RECORDING_DOC))["arrow_seconds"]
    for r in read_csv(csv_path):
        vec = wv[int(r["frame"])]["Arrows3D:vectors"]
        if r["vx_mps"] == "":
            assert vec == []
        else:
            assert math.isclose(np.linalg.norm(vec[0][:2]), float(r["speed_mps"]) * arrow_s, rel_tol=1e-4, abs_tol=1e-4)
    # the camera sits at the altitude, looking down
    for comps in by_frame(data["world/camera"]).values():
        assert math.isclose(comps["Transform3D:translation"][0][2], -ALT, abs_tol=1e-4)


def test_camera_rotation_follows_the_flight_attitude(corners_run, flight):
    """world/camera's Transform3D per frame is the synthetic flight's true camera attitude
    (uavtune.synth.nadir: yaw_matrix(yaw) @ level_from_camera(roll, pitch)), read back from Rerun's
    column-major Mat3x3."""
    from uavtune.pipelines.camera import level_from_camera, yaw_matrix

    truth = {int(r["frame"]): r for r in read_csv(flight / "truth.csv")}
    poses = by_frame(load(corners_run[1])["world/camera"])
    assert sorted(poses) == sorted(truth)
    for f, comps in poses.items():
        t = truth[f]
        want = yaw_matrix(float(t["yaw_deg"])) @ level_from_camera(float(t["roll_deg"]), float(t["pitch_deg"]))
        got = np.array(comps["Transform3D:mat3x3"][0], np.float64).reshape(3, 3).T  # columns -> matrix
        assert np.allclose(got, want, atol=1e-4), f
        assert not np.allclose(got, got.T, atol=1e-2), "yaw 10 deg: a transposed layout would show"


def test_deferred_fields_equal_rerun_conversions(tmp_path):
    """ColumnBuffer's batch conversions (strips from a block of tails, id labels, track colours,
    3x3 matrices) give what Rerun's own per-value conversions give, frame by frame, across a
    change of the tails' width in the middle of a batch."""
    rng = np.random.default_rng(5)
    out = tmp_path / "d.rrd"
    rec = rr.RecordingStream("uavtune-test")
    rec.save(out)
    cols = columns.ColumnBuffer(rec, every=4)
    want = {}
    for f in range(7):
        width = 3 if f < 2 else 6  # the tail_length slider moved
        n = int(rng.integers(0, 7)) if f != 3 else 0
        block = rng.normal(size=(n, width, 2)).astype(np.float32) * 100
        counts = rng.integers(0, width + 1, n)
        kept = counts >= 2
        ids = rng.integers(0, 10**6, n)[kept]
        ang = rng.uniform(-3, 3, 3)
        mat = np.asarray(yaw_pitch_roll(*ang), np.float32).reshape(1, 3, 3)
        cols.start_frame(f, f / 10)
        if n:
            cols.add(
                "tracks",
                rr.LineStrips2D,
                strips=columns.deferred_strips(block, counts, kept),
                labels=columns.deferred_ids(ids),
                colors=columns.deferred_colors(ids),
            )
        else:
            cols.add("tracks", rr.LineStrips2D, strips=columns.strips_array([]))
        cols.add("pose", rr.Transform3D, mat3x3=columns.deferred_mat3x3(mat))
        cols.end_frame()
        want[f] = ([block[k, : counts[k]] for k in np.flatnonzero(kept)], ids, mat[0])
    cols.flush()
    rec.flush()
    rec.disconnect()
    data = load(out)
    tracks, poses = by_frame(data["tracks"]), by_frame(data["pose"])
    assert sorted(tracks) == sorted(poses) == list(range(7))
    for f, (strips, ids, mat) in want.items():
        got = tracks[f]
        assert len(got["LineStrips2D:strips"]) == len(strips)
        for g, w in zip(got["LineStrips2D:strips"], strips):
            assert np.array_equal(np.array(g, np.float32).reshape(-1, 2), w)
        if len(strips):
            assert got["LineStrips2D:labels"] == [str(int(i)) for i in ids]
            assert (
                got["LineStrips2D:colors"] == rr.components.ColorBatch(columns.track_colors(ids)).pa_array.to_pylist()
            )
        assert poses[f]["Transform3D:mat3x3"] == rr.components.TransformMat3x3Batch(mat).pa_array.to_pylist()


def test_tails_as_a_plain_list_are_recorded_too(tmp_path):
    """A result whose tails are a plain list (not TailStore's block): the strips of two or more
    points are logged, with their track ids, one-point tails are left out."""
    from uavtune.pipelines.camera import CameraModel
    from uavtune.pipelines.groundspeed.common import GroundSpeedResult

    out = tmp_path / "l.rrd"
    rec = rr.RecordingStream("uavtune-test")
    rec.save(out)
    cols = columns.ColumnBuffer(rec)
    tails = [
        np.array([[1, 2], [3, 4], [5, 6]], np.float32),
        np.array([[7, 8]], np.float32),
        np.array([[9, 10], [11, 12]], np.float32),
    ]
    res = GroundSpeedResult(
        frame=0, t_s=0.0, points=np.array([t[-1] for t in tails]), track_ids=np.array([4, 5, 6]), tails=tails
    )
    cam = CameraModel(width=64, height=48, fx=50.0, fy=50.0, cx=32.0, cy=24.0)
    cols.start_frame(0, 0.0)
    groundspeed_family.record(columns.FrameContext(rec, cols, None, cam, 10.0, 1.0, set()), res)
    cols.end_frame()
    cols.flush()
    rec.flush()
    rec.disconnect()
    got = by_frame(load(out)["camera/overlay/tracks"])[0]
    assert [np.array(g, np.float32).tolist() for g in got["LineStrips2D:strips"]] == [
        tails[0].tolist(),
        tails[2].tolist(),
    ]
    assert got["LineStrips2D:labels"] == ["4", "6"]


def yaw_pitch_roll(a: float, b: float, c: float) -> np.ndarray:
    """A rotation matrix (not symmetric, so a transposed layout shows)."""
    ca, sa, cb, sb, cc, sc = np.cos(a), np.sin(a), np.cos(b), np.sin(b), np.cos(c), np.sin(c)
    rz = np.array([[ca, -sa, 0], [sa, ca, 0], [0, 0, 1]])
    ry = np.array([[cb, 0, sb], [0, 1, 0], [-sb, 0, cb]])
    rx = np.array([[1, 0, 0], [0, cc, -sc], [0, sc, cc]])
    return rz @ ry @ rx


def test_points_inliers_equal_csv_n_points(corners_run):
    csv_path, rrd = corners_run
    pts = by_frame(load(rrd)["camera/overlay/points"])
    n = 0
    for r in read_csv(csv_path):
        if r["vx_mps"] == "":
            continue
        comps = pts[int(r["frame"])]
        cls = np.array(comps["Points2D:class_ids"])
        assert len(cls) == len(comps["Points2D:positions"])
        assert int((cls == entities.CLASS_INLIER).sum()) == int(r["n_points"])
        n += 1
    assert n >= N - 2


def test_track_strips_carry_track_ids(corners_run):
    _, rrd = corners_run
    data = load(rrd)
    tracks, pts = by_frame(data["camera/overlay/tracks"]), by_frame(data["camera/overlay/points"])
    prev: dict[int, list] = {}
    continued = 0
    for f in sorted(tracks):
        strips = tracks[f]["LineStrips2D:strips"]
        ids = [int(s) for s in tracks[f]["LineStrips2D:labels"]]
        assert len(ids) == len(strips) > 0
        assert len(set(ids)) == len(ids), "one strip per track"
        cur = np.array(pts[f]["Points2D:positions"])
        now = {}
        for i, s in zip(ids, strips):
            s = np.array(s)
            assert len(s) >= 2
            assert np.abs(cur - s[-1]).max(axis=1).min() < 1e-3, "a strip ends at a current point"
            if i in prev:  # the same id continues the same track: its previous end is our second-last vertex
                assert np.allclose(s[-2], prev[i][-1], atol=1e-3)
                continued += 1
            now[i] = s
        prev = now
    assert continued > 100


def test_text_documents_parse_back_to_the_preset(corners_run, flight):
    _, rrd = corners_run
    pr = documents.read_preset(rrd)
    cls = pipelines.get_pipeline("groundspeed.corners")
    want = cls.param_set().resolve({"max_corners": 150})
    assert pr.pipeline == "groundspeed.corners"
    assert pr.params == want and pr.params["max_corners"] == 150
    # independently: the markdown holds a ```json block that is a preset file
    text = documents.read_text_document(rrd, "session/preset")
    doc = documents.extract_json_block(text)
    assert doc["schema"] == 1 and doc["pipeline"] == "groundspeed.corners"
    assert parse_preset(json.dumps(doc)).params == want
    cam = documents.extract_json_block(documents.read_text_document(rrd, "session/camera"))
    want_cam = json.loads((flight / "camera.json").read_text())
    for k in ("width", "height", "fx", "fy", "cx", "cy"):
        assert math.isclose(cam["camera_model"][k], want_cam[k])


def test_edges_regions_and_matches(edges_run):
    csv_path, rrd = edges_run
    data = load(rrd)
    assert "camera/overlay/regions" in data and "camera/overlay/matches" in data
    boxes = data["camera/overlay/regions"]["rows"]
    assert len(boxes) == N and all(len(c["Boxes2D:half_sizes"]) > 0 for _, _, c in boxes)
    rows = read_csv(csv_path)
    pts = by_frame(data["camera/overlay/points"])
    for r in rows:
        if r["vx_mps"] != "":
            cls = np.array(pts[int(r["frame"])]["Points2D:class_ids"])
            assert int((cls == entities.CLASS_INLIER).sum()) == int(r["n_points"])
    assert "camera/overlay/tracks" not in data  # edges has no tracks: nothing logged


from tests.helpers import ROOT  # noqa: E402

SAMPLE = ROOT / "samples" / "nadir"


@pytest.mark.skipif(
    not (SAMPLE / "sample.json").is_file(), reason="sample:nadir not generated (uavtune samples --regenerate)"
)
def test_sample_nadir_arrows_use_the_frame_altitude(tmp_path):
    """The bundled sample climbs (telemetry altitude per frame) and is mp4v: JPEG frames."""
    csv_path, rrd = tmp_path / "n.csv", tmp_path / "n.rrd"
    assert main(["run", "sample:nadir", "--csv", str(csv_path), "--rrd", str(rrd), "--quiet"]) == 0
    cam = json.loads((SAMPLE / "camera.json").read_text())
    f_px = 0.5 * (cam["fx"] + cam["fy"])
    tel = read_csv(SAMPLE / "telemetry.csv")
    tt = np.array([float(r["t_s"]) for r in tel])
    alt = np.array([float(r["altitude_m"]) for r in tel])
    data = load(rrd)
    vel = by_frame(data["camera/overlay/velocity"])
    rows = read_csv(csv_path)
    assert len(data["camera/image"]["rows"]) == len(rows)
    assert data["camera/image"]["rows"][0][2]["EncodedImage:media_type"] == ["image/jpeg"]
    for r in rows:
        if r["vx_mps"] == "":
            continue
        h = float(np.interp(float(r["t_s"]), tt, alt))
        want = np.array([float(r["vx_mps"]), float(r["vy_mps"])]) * f_px / h * 1.0
        assert np.allclose(vel[int(r["frame"])]["Arrows2D:vectors"], [want], atol=2e-3)


# -- options ---------------------------------------------------------------------------------------
def _session(flight: Path, source: str | None = None, pipeline: str = "groundspeed.corners"):
    from uavtune.session import Inputs, build_session

    return build_session(
        Inputs(
            source=source or str(flight / "flight.mp4"),
            pipeline=pipeline,
            camera=str(flight / "camera.json"),
            telemetry=str(flight / "telemetry.csv"),
        )
    )


def test_record_session_image_every_and_progress(flight, tmp_path):
    calls = []
    s = record.record_session(
        _session(flight),
        tmp_path / "e5.rrd",
        params=None,
        progress=lambda d, t: calls.append((d, t)),
        image_every=5,
        jpeg_quality=60,
    )
    assert s.frames == N and s.images == math.ceil(N / 5) and not s.cancelled
    assert calls[-1][0] == N and len(calls) == N
    data = load(tmp_path / "e5.rrd")
    assert [r[0] for r in data["camera/image"]["rows"]] == [0, 5, 10]
    assert len(data["camera/overlay/velocity"]["rows"]) == N
    settings = documents.extract_json_block(documents.read_text_document(tmp_path / "e5.rrd", entities.E_RECORDING_DOC))
    assert settings["image_every"] == 5 and settings["jpeg_quality"] == 60


def test_record_session_params_override_and_cancel(flight, tmp_path):
    sess = _session(flight)
    params = dict(sess.params, max_corners=80)
    s = record.record_session(sess, tmp_path / "p.rrd", params=params)
    assert documents.read_preset(tmp_path / "p.rrd").params["max_corners"] == 80
    s = record.record_session(sess, tmp_path / "c.rrd", progress=lambda d, t: d < 4)
    assert s.cancelled and s.path is None and s.frames == 4
    assert not (tmp_path / "c.rrd").exists()
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")], "no temporary file left"


def test_mp4v_is_jpeg_and_vp9_mp4_is_referenced(flight, tmp_path):
    from uavtune.synth.nadir import FlightSpec, write_flight

    r = record.Recorder(_session(flight), tmp_path / "a.rrd")
    assert r.image_mode == "jpeg" and "not one Rerun decodes" in r.video_note  # mp4v (fourcc FMP4)
    r.close(False)
    vp9 = write_flight(FlightSpec(width=W, height=H, n_frames=6, altitude_m=ALT), tmp_path / "vp9", codec="vp09")
    s = record.record_session(_session(vp9), tmp_path / "v.rrd")
    assert s.image_mode == "video" and s.images == 0
    data = load(tmp_path / "v.rrd")
    assert "AssetVideo:blob" in data["assets/video"]["static"]
    refs = data["camera/image"]["rows"]
    assert len(refs) == 6
    ts = [
        c["VideoFrameReference:timestamp"][0]
        if isinstance(c["VideoFrameReference:timestamp"], list)
        else c["VideoFrameReference:timestamp"]
        for _, _, c in refs
    ]
    assert ts == sorted(ts) and len(set(ts)) == 6
    with pytest.raises(UserError):
        record.Recorder(_session(flight), tmp_path / "b.rrd", video="reference")


def test_bad_options_are_user_errors(flight, tmp_path):
    sess = _session(flight)
    for kw in (
        {"jpeg_quality": 0},
        {"jpeg_quality": 101},
        {"image_every": 0},
        {"video": "h264"},
        {"arrow_seconds": 0.0},
    ):
        with pytest.raises(UserError):
            record.Recorder(sess, tmp_path / "x.rrd", **kw)
    assert not list(tmp_path.iterdir())


def _fake_session(name: str):
    """What Recorder reads from a Session, for families whose real inputs (a runway reference,
    an ONNX model) the test does not have."""
    from types import SimpleNamespace

    from uavtune.pipelines.camera import CameraModel

    cls = pipelines.get_pipeline(name)
    return SimpleNamespace(
        pipeline_name=name,
        params=cls.param_set().resolve({}),
        preset_note="",
        inputs=SimpleNamespace(source="test", telemetry=None),
        source=SimpleNamespace(kind="folder", path="test", spec="test"),
        camera=CameraModel.from_hfov(W, H, 70.0),
        camera_desc="test",
        altitude=None,
    )


def _frames(n: int):
    from uavtune.pipelines.base import Frame

    for i in range(n):
        yield Frame(i, i / 10, np.full((H, W, 3), 40 * i, np.uint8))


@pytest.mark.skipif("runway" not in pipelines.REGISTRY, reason="no runway pipeline")
def test_runway_family(tmp_path):
    from types import SimpleNamespace

    rec = record.Recorder(_fake_session("runway"), tmp_path / "r.rrd")
    outline = np.array([[100, 150], [220, 150], [180, 60], [140, 60]], float)
    for f in _frames(3):
        ok = f.index > 0
        rec.log(
            f,
            SimpleNamespace(
                ok=ok,
                n_matches=40,
                n_inliers=30 if ok else 0,
                mse=12.5 if ok else None,
                outline=outline if ok else None,
                threshold=outline[:2] if ok else None,
                centreline=None,
                extended_centreline=None,
                fpm=np.array([160.0, 90.0]),
                touchdown=np.array([160.0, 140.0]) if ok else None,
                points=np.zeros((5, 2)),
                inliers=np.array([1, 1, 0, 1, 0], bool),
                scale=1.5 + f.index if ok else None,
                keyframe=-1 if f.index < 2 else 1,
                mode="re-acquire" if f.index == 1 else "track",
            ),
        )
    rec.close(True)
    data = load(tmp_path / "r.rrd")
    # the anchor as metrics: the scale against the reference, the key-frame, re-acquisitions
    assert [r[0] for r in data["metrics/scale"]["rows"]] == [1, 2]
    assert len(data["metrics/keyframe"]["rows"]) == len(data["metrics/reacquire"]["rows"]) == 3
    rw = by_frame(data["camera/overlay/runway"])
    assert sorted(rw) == [1, 2] and len(rw[1]["LineStrips2D:strips"]) == 2
    assert np.allclose(rw[1]["LineStrips2D:strips"][0], np.vstack([outline, outline[:1]]))
    assert rw[1]["LineStrips2D:labels"] == ["outline", "threshold"]
    assert [r[0] for r in data["metrics/mse"]["rows"]] == [1, 2]
    assert len(data["metrics/n_inliers"]["rows"]) == 3
    assert len(by_frame(data["camera/overlay/markers"])[2]["Points2D:positions"]) == 2


@pytest.mark.skipif("neighbours" not in pipelines.REGISTRY, reason="no neighbours pipeline")
def test_neighbours_family(tmp_path):
    from types import SimpleNamespace

    rec = record.Recorder(_fake_session("neighbours"), tmp_path / "n.rrd")
    for f in _frames(3):
        tracks = [
            SimpleNamespace(track_id=7, seen=True, xyz_m=(10.0 + f.index, 1.0, 2.0), range_m=10.3 + f.index),
            SimpleNamespace(track_id=9, seen=f.index != 1, xyz_m=(20.0, -3.0, 0.5), range_m=20.2),
        ]
        det = SimpleNamespace(
            boxes=np.array([[10, 10, 50, 30], [100, 50, 120, 60], [200, 100, 210, 104], [0, 0, 8, 8]], float),
            scores=np.array([0.9, 0.4, 0.15, 0.12]),
        )
        # box 3 continues track 9 from the second stage (below confidence); box 4 no track took
        rec.log(
            f,
            SimpleNamespace(
                ok=True, detections=det, det_track_ids=np.array([7, 0, 9, 0]), tracks=tracks, confidence=0.3
            ),
        )
    rec.close(True)
    data = load(tmp_path / "n.rrd")
    nb = by_frame(data["world/neighbours"])
    assert nb[0]["Points3D:labels"] == ["7", "9"] and nb[1]["Points3D:labels"] == ["7"]
    assert np.allclose(nb[2]["Points3D:positions"][0], [12.0, 1.0, 2.0])
    assert "Transform3D:mat3x3" in data["world/neighbours"]["static"]  # body frame -> world axes
    boxes = by_frame(data["camera/overlay/detections"])[0]
    assert np.allclose(boxes["Boxes2D:centers"], [[30, 20], [110, 55], [205, 102]])
    assert boxes["Boxes2D:labels"] == ["#7 0.90", "0.40", "#9 0.15"]
    assert boxes["Boxes2D:class_ids"] == [entities.CLASS_TRACK, entities.CLASS_DETECTION, entities.CLASS_TRACK]
    weak = by_frame(data["camera/overlay/weak"])[0]
    assert np.allclose(weak["Boxes2D:centers"], [[4, 4]]) and weak["Boxes2D:labels"] == ["0.12"]
    assert [c["Scalars:scalars"][0] for _, _, c in data["metrics/n_detections"]["rows"]] == [2.0, 2.0, 2.0]
    # the default blueprint hides the weak boxes (as the GUI does by default)
    reader = RrdReader(str(tmp_path / "n.rrd"))
    hidden = {
        ch.entity_path.split("/overrides/", 1)[1].rsplit("/", 1)[0]
        for ch in reader.stream(store=reader.blueprints()[0])
        if "/overrides/" in ch.entity_path
        and "EntityBehavior:visible" in ch.to_record_batch().schema.names
        and ch.to_record_batch().column("EntityBehavior:visible").to_pylist() == [[False]]
    }
    assert hidden == {"camera/overlay/weak"}
    assert [c["Scalars:scalars"][0] for _, _, c in data["metrics/range_m"]["rows"]] == pytest.approx([10.3, 11.3, 12.3])


# -- bad output paths ------------------------------------------------------------------------------
def _count_steps(monkeypatch) -> list:
    calls = []
    for cls in pipelines.REGISTRY.values():
        orig = cls.step
        monkeypatch.setattr(cls, "step", lambda self, frame, _o=orig: (calls.append(1), _o(self, frame))[1])
    return calls


def test_missing_folder_is_exit_2_before_processing(flight, tmp_path, capsys, monkeypatch):
    steps = _count_steps(monkeypatch)
    bad = tmp_path / "nope" / "out.rrd"
    rc = main(
        [
            "run",
            str(flight / "flight.mp4"),
            "--pipeline",
            "groundspeed.corners",
            "--altitude",
            "40",
            "--csv",
            str(tmp_path / "out.csv"),
            "--rrd",
            str(bad),
            "--quiet",
        ]
    )
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and "does not exist" in err and "--rrd" in err
    assert steps == [] and not (tmp_path / "out.csv").exists()
    with pytest.raises(UserError, match="does not exist"):
        record.Recorder(_session(flight), bad)
    with pytest.raises(UserError, match="is a folder"):
        record.Recorder(_session(flight), tmp_path)


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0, reason="root can write into read-only folders")
def test_read_only_folder_is_exit_2_before_processing(flight, tmp_path, capsys, monkeypatch):
    steps = _count_steps(monkeypatch)
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        rc = main(
            [
                "run",
                str(flight / "flight.mp4"),
                "--pipeline",
                "groundspeed.corners",
                "--altitude",
                "40",
                "--rrd",
                str(ro / "out.rrd"),
                "--quiet",
            ]
        )
        err = capsys.readouterr().err.strip()
        assert rc == 2 and len(err.splitlines()) == 1 and "permission" in err
        assert steps == []
        with pytest.raises(UserError, match="permission"):
            record.Recorder(_session(flight), ro / "out.rrd")
    finally:
        ro.chmod(0o700)


def test_no_permission_message_even_as_root(flight, tmp_path, capsys, monkeypatch):
    """The same path as the chmod test, with the permission check simulated (runs as root too)."""
    steps = _count_steps(monkeypatch)
    ro = tmp_path / "ro"
    ro.mkdir()
    real = os.access
    monkeypatch.setattr(os, "access", lambda p, mode, **kw: False if Path(p) == ro else real(p, mode, **kw))
    rc = main(
        [
            "run",
            str(flight / "flight.mp4"),
            "--pipeline",
            "groundspeed.corners",
            "--altitude",
            "40",
            "--rrd",
            str(ro / "out.rrd"),
            "--quiet",
        ]
    )
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and "permission" in err and steps == []
    with pytest.raises(UserError, match="no permission"):
        record.Recorder(_session(flight), ro / "out.rrd")
    assert not list(ro.iterdir())


# -- viewing ---------------------------------------------------------------------------------------
def test_viewer_env_turns_analytics_off(monkeypatch):
    monkeypatch.delenv("CI", raising=False)
    assert viewer.viewer_env()["CI"]
    monkeypatch.setenv("UAVTUNE_RERUN_ANALYTICS", "1")
    assert "CI" not in viewer.viewer_env()


def test_view_rejects_bad_files(tmp_path):
    (tmp_path / "x.rrd").write_text("not a recording")
    for f in (tmp_path / "missing.rrd", tmp_path / "x.rrd", tmp_path):
        with pytest.raises(UserError):
            viewer.view(f)


def test_a_cut_recording_is_viewable_with_one_warning_line(corners_run, tmp_path, capsys):
    assert viewer._check_rrd(corners_run[1]) == corners_run[1]
    assert capsys.readouterr().err == ""  # a whole recording: nothing to say
    data = corners_run[1].read_bytes()
    cut = tmp_path / "cut.rrd"
    cut.write_bytes(data[: len(data) // 2])
    assert viewer._check_rrd(cut) == cut  # still shown: Rerun reads up to the last complete message
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"uavtune: warning: {cut}: "), err
    assert "cut short or damaged" in err[0] and "_rrd_reader" not in err[0]
    cut.write_bytes(data[:4])
    with pytest.raises(UserError) as e:
        viewer._check_rrd(cut)
    assert str(e.value).startswith(f"{cut}: not a Rerun recording") and "\n" not in str(e.value)


def test_spawn_without_display_is_one_line_error(corners_run, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(viewer.sys, "platform", "linux")
    with pytest.raises(UserError) as e:
        viewer.view(corners_run[1], spawn=True)
    assert "\n" not in str(e.value)


@pytest.mark.skipif(viewer.rerun_executable() is None, reason="the rerun CLI is not installed")
def test_web_viewer_serves_locally_with_csp(corners_run):
    with viewer.WebViewer(corners_run[1], port=0) as v:
        assert v.url.startswith("http://127.0.0.1:") and "rerun%2Bhttp%3A%2F%2F127.0.0.1" in v.url
        with urllib.request.urlopen(v.url, timeout=10) as r:
            body = r.read()
            csp = r.headers["Content-Security-Policy"]
        assert r.status == 200 and b"<html" in body.lower()
        assert "connect-src 'self' http://127.0.0.1:" in csp and "tel.rerun.io" not in csp
        # the viewer plays a referenced video from a data: URL (without it: a spinner in its place)
        assert "media-src 'self' data: blob:" in csp
        assert v.proc.poll() is None
    assert v.proc.poll() is not None


@pytest.mark.skipif(viewer.rerun_executable() is None, reason="the rerun CLI is not installed")
def test_view_stops_its_rerun_child_and_frees_its_ports_on_sigterm(corners_run):
    import re
    import signal
    import socket
    import subprocess
    import sys

    proc = subprocess.Popen(
        [sys.executable, "-m", "uavtune.cli", "view", str(corners_run[1]), "--port", "0"],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    try:
        line = proc.stdout.readline()
        m = re.search(r"http://127\.0\.0\.1:(\d+)/\?url=rerun%2Bhttp%3A%2F%2F127\.0\.0\.1%3A(\d+)", line)
        assert m, line
        port, grpc = int(m.group(1)), int(m.group(2))
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=10) as r:
            assert r.status == 200
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(20) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    for p in (port, grpc):  # nothing listens there any more: the Rerun child is gone with us
        with socket.socket() as s:
            assert s.connect_ex(("127.0.0.1", p)) != 0, p


def test_view_help_explains_every_option(capsys):
    with pytest.raises(SystemExit):
        main(["view", "--help"])
    out = capsys.readouterr().out
    assert "a recording made by" in out and "next free one" in out and "native viewer" in out


@pytest.mark.skipif(viewer.rerun_executable() is None, reason="the rerun CLI is not installed")
def test_web_viewer_lets_in_only_its_own_origin(corners_run):
    """Another origin, another host name, a method other than GET, a WebSocket upgrade and a raw
    traversal path are refused; the page is not frameable by other origins."""
    import http.client
    import socket

    def req(port, method="GET", path="/", headers=None):
        c = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
        c.request(method, path, headers={"Host": f"127.0.0.1:{port}", **(headers or {})})
        r = c.getresponse()
        out = r.status, r.headers, r.read()
        c.close()
        return out

    with viewer.WebViewer(corners_run[1], port=0) as v:
        port = v.port
        status, h, body = req(port, headers={"Origin": f"http://localhost:{port}"})
        assert status == 200 and b"<html" in body.lower()
        assert "frame-ancestors 'self'" in h["Content-Security-Policy"]
        assert h["X-Frame-Options"] == "SAMEORIGIN" and h["X-Content-Type-Options"] == "nosniff"
        status, _, body = req(port, headers={"Origin": "http://127.0.0.1:1"})
        assert status == 403 and b"origin http://127.0.0.1:1 is not allowed" in body
        status, _, body = req(port, headers={"Host": f"evil.example:{port}"})
        assert status == 403 and b"unknown host" in body
        assert req(port, "POST")[0] == 405
        status, _, _ = req(port, headers={"Upgrade": "websocket", "Connection": "Upgrade"})
        assert status == 403
        with socket.create_connection(("127.0.0.1", port), timeout=10) as s:
            s.sendall(f"GET /../../../../etc/passwd HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\n\r\n".encode())
            data = s.recv(65536)
        assert data.split()[1] == b"404" and b"root:" not in data
        assert req(port)[0] == 200  # still serving


def _exif_orientation_segment(orientation: int) -> bytes:
    """An APP1 Exif segment holding only IFD0's Orientation tag (little-endian TIFF)."""
    tiff = (
        b"II*\x00"
        + (8).to_bytes(4, "little")
        + (1).to_bytes(2, "little")
        + (0x0112).to_bytes(2, "little")
        + (3).to_bytes(2, "little")
        + (1).to_bytes(4, "little")
        + orientation.to_bytes(2, "little")
        + b"\x00\x00"
        + (0).to_bytes(4, "little")
    )
    body = b"Exif\x00\x00" + tiff
    return b"\xff\xe1" + (len(body) + 2).to_bytes(2, "big") + body


def _image_blobs(rrd: Path) -> dict[int, bytes]:
    """frame -> the bytes of its camera/image EncodedImage"""
    out = {}
    for f, c in by_frame(load(rrd)["camera/image"]).items():
        b = c["EncodedImage:blob"]
        out[f] = bytes(b[0] if b and isinstance(b[0], list) else b)
    return out


def test_jpeg_folder_frames_are_logged_as_their_own_files(flight, tmp_path):
    import cv2

    from uavtune.io.sources import open_source

    folder = tmp_path / "frames"
    folder.mkdir()
    (folder / "source.json").write_text('{"fps": 30}')
    src = open_source(str(flight / "flight.mp4"))
    frames = [f.image for f in src][:8]
    for i, img in enumerate(frames):
        if i == 5:
            cv2.imwrite(str(folder / f"{i:06d}.png"), img)
            continue
        data = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 92])[1].tobytes()
        if i == 6:  # EXIF orientation 3 = turned by 180 degrees: OpenCV decodes it upright
            data = data[:2] + _exif_orientation_segment(3) + data[2:]
        (folder / f"{i:06d}.jpg").write_bytes(data)
    raw6 = np.fromfile(str(folder / "000006.jpg"), np.uint8)
    assert (
        media.jpeg_orientation(raw6) == 3
        and media.jpeg_orientation(np.fromfile(str(folder / "000000.jpg"), np.uint8)) == 1
    )
    assert media.jpeg_orientation(b"\x89PNG\r\n") is None
    upright6 = cv2.imdecode(raw6, cv2.IMREAD_COLOR)
    assert (
        np.abs(
            upright6.astype(int)
            - cv2.rotate(cv2.imdecode(raw6, cv2.IMREAD_COLOR | cv2.IMREAD_IGNORE_ORIENTATION), cv2.ROTATE_180).astype(
                int
            )
        ).max()
        == 0
    )

    s = record.record_session(_session(flight, source=str(folder)), tmp_path / "f.rrd", jpeg_quality=50)
    assert s.image_mode == "files" and s.frames == 8 and s.images == 8
    blobs = _image_blobs(tmp_path / "f.rrd")
    assert sorted(blobs) == list(range(8))
    for i in range(8):
        own = (folder / f"{i:06d}.{'png' if i == 5 else 'jpg'}").read_bytes()
        if i in (5, 6):  # the PNG and the rotated JPEG are encoded (upright, as the pipeline saw them)
            assert blobs[i] != own and blobs[i][:2] == b"\xff\xd8"
            got = cv2.imdecode(np.frombuffer(blobs[i], np.uint8), cv2.IMREAD_COLOR).astype(int)
            want = (frames[5] if i == 5 else upright6).astype(int)
            assert np.abs(got - want).mean() < 6
        else:
            assert blobs[i] == own
    assert s.image_bytes == sum(len(b) for b in blobs.values())

    s = record.record_session(_session(flight, source=str(folder)), tmp_path / "j.rrd", video="jpeg")
    assert s.image_mode == "jpeg"
    blobs = _image_blobs(tmp_path / "j.rrd")
    assert sorted(blobs) == list(range(8)) and blobs[0] != (folder / "000000.jpg").read_bytes()


def test_benchmark_interval_of_the_median_covers_it():
    """record_bench's interval of the median (the overhead figure's 90 % interval): the ranks of
    the textbook table (n = 10 -> 2nd..9th value, coverage 97.9 %; 3rd..8th would be 89.1 %),
    too few values -> None, and drawn samples whose true median is known fall inside it at the
    promised rate."""
    from uavtune.benchmarks import record_bench as rb

    assert rb.median_ci([float(v) for v in range(10, 0, -1)]) == (2.0, 9.0)
    assert rb.median_ci([3.0, 1.0, 2.0, 5.0, 4.0]) == (1.0, 5.0)  # 1 - 2/32 = 93.8 %
    assert rb.median_ci([1.0, 2.0, 3.0, 4.0]) is None  # best: 1 - 2/16 = 87.5 %
    rng = np.random.default_rng(1)
    hits = sum(
        lo <= 1.2 <= hi for lo, hi in (rb.median_ci(list(1.2 + rng.standard_normal(9) * 0.05)) for _ in range(2000))
    )
    assert 0.90 <= hits / 2000 <= 0.99  # exact coverage for n = 9: 1 - 2 * 10/512 = 96.1 %
    # pooling runs: the ratios of every run's pairs together, each kind on its own
    run_a = {
        "overhead": {"source": "s", "all_plain_s": [10.0, 8.0], "all_rrd_s": [11.0, 10.0]},
        "overhead_video": {"source": "v", "all_plain_s": [5.0], "all_rrd_s": [5.5]},
    }
    run_b = {"overhead": {"source": "s", "all_plain_s": [9.0, 4.0, 6.0], "all_rrd_s": [9.9, 6.0, 6.3]}}
    pooled = rb.pool_runs([run_a, run_b])
    ratios = [1.1, 1.25, 1.1, 1.5, 1.05]
    assert pooled["overhead"]["pairs"] == 5 and pooled["overhead"]["runs"] == 2
    assert pooled["overhead"]["ratio_wall_paired"] == pytest.approx(sorted(ratios)[2])
    assert pooled["overhead"]["ratio_wall_paired_ci90"] == pytest.approx(rb.median_ci(ratios))
    assert pooled["overhead_video"]["pairs"] == 1 and "overhead_jpegs" not in pooled
