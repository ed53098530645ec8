"""The synthetic approach generator's truth, and the pipeline's overlay geometry against it."""

import csv
import json
import math
import re

import cv2
import numpy as np
import pytest

import uavtune.pipelines as pipelines
from uavtune.cli import main
from uavtune.families.runway import draw_runway
from uavtune.io.runway import runway_from_dict
from uavtune.pipelines.base import Context, Frame
from uavtune.pipelines.runway.homography import corner_error, transfer
from uavtune.synth.approach import (
    ApproachRenderer,
    ApproachSpec,
    nominal_pose,
    poses,
    project,
    runway_points,
    write_approach,
)

SPEC = ApproachSpec(
    width=480,
    height=270,
    n_frames=8,
    runway_length_m=1500.0,
    ref_distance_m=500.0,
    start_m=506.0,
    end_m=494.0,
    att_err_deg=1.5,
    pos_err_m=4.0,
    seed=3,
)


@pytest.fixture(scope="module")
def approach():
    r = ApproachRenderer(SPEC)
    ref = r.reference()
    frames = [r.render(i) for i in range(SPEC.n_frames)]
    return r, ref, frames


def test_truth_homography_is_the_plane_mapping(approach):
    r, _, _ = approach
    rp = runway_points(SPEC)
    rw = r.runway_json()
    for i in (0, 4, 7):
        row = r.truth_row(i)
        Ht = np.array([row[f"h{a}{b}"] for a in range(3) for b in range(3)]).reshape(3, 3)
        # reference pixels of the corners, mapped by the truth H == the corners projected directly
        direct = project(r.K, r.poses[i], rp["corners"])
        assert np.allclose(transfer(Ht, np.array(rw["corners"])), direct, atol=1e-3)
        assert np.allclose(direct, [[row[f"c{k}u"], row[f"c{k}v"]] for k in range(4)], atol=1e-9)
        assert row["pos_err_m"] <= 10.0 and row["att_err_deg"] <= 2.0
    # the nominal pose looks at the aim point: it is at the principal point of the reference
    td = project(r.K, nominal_pose(SPEC, SPEC.ref_distance_m), rp["touchdown"])[0]
    assert np.allclose(td, [r.camera.cx, r.camera.cy], atol=1e-6)


def test_rendering_agrees_with_the_truth(approach):
    """The reference warped by the truth H matches the frame on the ground (the sky is not on
    the plane): a correlation near 1 (the frames have noise and a gain drift), far above the
    reference's own correlation with the frame."""
    r, ref, frames = approach
    rg = cv2.cvtColor(ref, cv2.COLOR_BGR2GRAY)
    for i in (2, 5):
        g = cv2.cvtColor(frames[i], cv2.COLOR_BGR2GRAY).astype(np.float64)
        Ht = r.truth_h(i)
        warped = cv2.warpPerspective(rg, Ht, (SPEC.width, SPEC.height)).astype(np.float64)
        valid = cv2.warpPerspective(np.full_like(rg, 255), Ht, (SPEC.width, SPEC.height), flags=cv2.INTER_NEAREST)
        valid = cv2.erode(valid, None, iterations=2) > 0
        valid[: int(SPEC.height * 0.55)] = False  # the ground below the horizon
        c_truth = np.corrcoef(warped[valid], g[valid])[0, 1]
        c_none = np.corrcoef(rg.astype(np.float64)[valid], g[valid])[0, 1]
        assert c_truth > 0.97 and c_truth > c_none + 0.1


def test_pipeline_tracks_the_approach_and_the_overlay_matches_the_truth(approach):
    r, ref, frames = approach
    rw = runway_from_dict(r.runway_json())
    pipe = pipelines.get_pipeline("runway")({}, Context(camera=r.camera, extra={"reference": ref, "runway": rw}))
    errs = []
    for i, img in enumerate(frames):
        res = pipe.step(Frame(i, i / SPEC.fps, img))
        assert res.ok, res.note
        errs.append(corner_error(res.H, r.truth_h(i), rw.corners))
        row = r.truth_row(i)
        truth_corners = np.array([[row[f"c{k}u"], row[f"c{k}v"]] for k in range(4)])
        assert np.abs(res.outline - truth_corners).max() < 1.5
        assert np.linalg.norm(res.touchdown - [row["touchdown_u"], row["touchdown_v"]]) < 1.0
        # deviations: the aim point against the principal point, in pixels and degrees
        cam = r.camera
        lat = math.degrees(math.atan2(row["touchdown_u"] - cam.cx, cam.fx))
        ver = math.degrees(math.atan2(row["touchdown_v"] - cam.cy, cam.fy))
        assert abs(res.deviation_deg[0] - lat) < 0.05 and abs(res.deviation_deg[1] - ver) < 0.05
        # the extended centreline continues the centreline toward the camera (down the image)
        far, near = res.centreline
        a, b = res.extended_centreline
        assert np.allclose(a, near) and b[1] > near[1]
        d1, d2 = (near - far) / np.linalg.norm(near - far), (b - a) / np.linalg.norm(b - a)
        assert abs(d1[0] * d2[1] - d1[1] * d2[0]) < 1e-9
    assert res.mode == "track"
    assert np.median(errs) < 1.0 and max(errs) < 3.0
    img = draw_runway(frames[-1].copy(), res)
    assert img.shape == frames[-1].shape and np.any(img != frames[-1])


def test_epipolar_geometry_on_the_flat_approach_is_flagged_degenerate(approach):
    """All matched points lie on the ground plane: F between frames is not determined."""
    r, ref, frames = approach
    pipe = pipelines.get_pipeline("runway")({"epipolar": True}, Context(camera=r.camera, extra={"reference": ref}))
    for i in range(3):
        res = pipe.step(Frame(i, i / SPEC.fps, frames[i]))
    assert res.F is not None and res.f_degenerate
    assert len(res.epi_points) == len(res.epi_prev) == len(res.epi_inliers) >= 8


def test_written_approach_runs_through_the_cli(tmp_path):
    spec = ApproachSpec(
        width=320,
        height=180,
        n_frames=3,
        runway_length_m=1200.0,
        ref_distance_m=450.0,
        start_m=452.0,
        end_m=448.0,
        att_err_deg=1.0,
        pos_err_m=2.0,
        seed=4,
    )
    d = write_approach(spec, tmp_path / "ap", video=False)
    for name in ("reference.png", "runway.json", "camera.json", "truth.csv", "approach.json"):
        assert (d / name).is_file()
    rw = json.loads((d / "runway.json").read_text())
    assert rw["reference_size"] == [320, 180]
    out = tmp_path / "o.csv"
    assert (
        main(
            [
                "run",
                str(d / "frames"),
                "--pipeline",
                "runway",
                "--fps",
                "30",
                "--reference",
                str(d / "reference.png"),
                "--runway",
                str(d / "runway.json"),
                "--camera",
                str(d / "camera.json"),
                "--csv",
                str(out),
                "--quiet",
            ]
        )
        == 0
    )
    rows = list(csv.DictReader(open(out)))
    truth = list(csv.DictReader(open(d / "truth.csv")))
    assert len(rows) == len(truth) == 3
    for r, t in zip(rows, truth):
        assert r["ok"] == "1"
        Hm = np.array([float(r[f"h{i}{j}"]) for i in range(3) for j in range(3)]).reshape(3, 3)
        Ht = np.array([float(t[f"h{i}{j}"]) for i in range(3) for j in range(3)]).reshape(3, 3)
        assert corner_error(Hm, Ht, np.array(rw["corners"])) < 1.5


def test_default_runway_dimensions_come_from_lard():
    from uavtune.synth.approach import LARD_DB, lard_runway

    if not LARD_DB.is_file():
        pytest.skip(f"LARD runway database not found at {LARD_DB} (set UAVTUNE_DATA)")
    d = lard_runway("LFST", "23")
    spec = ApproachSpec()
    assert abs(d["length_m"] - spec.runway_length_m) < 1.0 and abs(d["width_m"] - spec.runway_width_m) < 0.5


def test_whole_approaches_run_from_first_sight_to_the_flare():
    from uavtune.synth.approach import RUNWAYS, whole_approach

    specs = [whole_approach(seed, width=320, height=180, n_frames=12) for seed in range(12)]
    for s in specs:
        s.validate()
        assert 500 <= s.start_m <= 1000 and s.end_m <= 100 and s.ref_distance_m == s.start_m
        assert s.att_err_deg >= 1.0 and s.pos_err_m >= 4.0 and s.noise_sigma >= 1.0
    assert len({s.airport for s in specs}) >= 3 and {s.airport for s in specs} <= {r[0] for r in RUNWAYS}
    assert whole_approach(5) == whole_approach(5)  # deterministic for a seed
    dist = [specs[0].aim_m - p.C[0] for p in poses(specs[0])]
    assert abs(dist[0] - specs[0].start_m) < 15 and abs(dist[-1] - specs[0].end_m) < 15


def test_whole_approaches_never_fly_far_below_the_glide_path():
    from uavtune.synth.approach import HEIGHT_ERR_FREE, HEIGHT_ERR_MAX, _bounded_height_error, whole_approach

    worst = 1.0
    for seed in range(600):
        spec = whole_approach(seed, n_frames=90)
        for i, p in enumerate(poses(spec)):
            d = spec.start_m + (spec.end_m - spec.start_m) * i / (spec.n_frames - 1)  # the frame's place on the path
            worst = min(worst, p.C[2] / nominal_pose(spec, d).C[2])
    # the unbounded error put seed 502's camera under the runway; now never below half the glide path
    assert 1.0 - HEIGHT_ERR_MAX - 1e-9 <= worst < 1.0 - HEIGHT_ERR_FREE
    # small errors and every error upward are as drawn; the squeeze is continuous and monotone
    nom = 8.0
    for dz in (-1.9, -0.5, 0.0, 3.0, 30.0):
        assert _bounded_height_error(dz, nom) == dz
    xs = np.linspace(-40.0, 0.0, 4001)
    ys = np.array([_bounded_height_error(x, nom) for x in xs])
    assert np.all(np.diff(ys) >= 0) and np.max(np.abs(np.diff(ys))) < 0.011 and ys.min() >= -HEIGHT_ERR_MAX * nom - 1e-9


def test_the_generator_writes_a_longer_larger_whole_approach(tmp_path):
    from uavtune.synth.approach import main as generate

    out = tmp_path / "long"
    assert generate(["--whole", "5", "--frames", "2", "--start", "1500", "--size", "320x180", "--out", str(out)]) == 0
    spec = json.loads((out / "approach.json").read_text())
    assert spec["start_m"] == spec["ref_distance_m"] == 1500.0 and (spec["width"], spec["height"]) == (320, 180)
    assert cv2.imread(str(out / "reference.png")).shape == (180, 320, 3)
    with pytest.raises(SystemExit):
        generate(["--whole", "5", "--size", "big", "--out", str(tmp_path / "x")])
    with pytest.raises(SystemExit):
        generate(["--whole", "5", "--start", "20", "--out", str(tmp_path / "y")])


def test_benchmark_error_of_the_visible_runway():
    """The whole-approach benchmark's error: zero for the truth, the shift for a shifted
    estimate; near the end the threshold is behind the camera and the outline is clipped."""
    from uavtune.benchmarks.runway_bench import runway_error, visible_runway
    from uavtune.synth.approach import camera_for, truth_h, whole_approach

    spec = whole_approach(3, width=320, height=180, n_frames=10)
    K, ref = camera_for(spec).K, nominal_pose(spec, spec.ref_distance_m)
    corners = project(K, ref, runway_points(spec)["corners"])
    path = poses(spec)
    first, last = truth_h(K, ref, path[0]), truth_h(K, ref, path[-1])
    assert len(visible_runway(first, corners, 320, 180)) == 4  # the whole runway ahead
    v = visible_runway(last, corners, 320, 180)
    assert len(v) >= 3 and np.all((v >= -1e-6) & (v <= [319 + 1e-6, 179 + 1e-6]))
    assert runway_error(last, last, corners, 320, 180) < 1e-6
    shift = np.array([[1, 0, 0.7], [0, 1, 0], [0, 0, 1.0]])
    assert abs(runway_error(shift @ last, last, corners, 320, 180) - 0.7) < 1e-6
    assert runway_error(None, last, corners, 320, 180) == math.inf


def test_benchmark_offset_of_the_drawn_outline_ignores_a_slide_along_the_runway():
    """A runway longer than the frame: moved along its own edges the drawn outline stays where
    it was (offset 0, while the vertices' transfer error is the slide); moved across, the
    offset is the move."""
    from uavtune.benchmarks.runway_bench import outline_offset, runway_error

    corners = np.array([[100.0, -500.0], [140.0, -500.0], [140.0, 700.0], [100.0, 700.0]])
    truth = np.eye(3)
    along = np.array([[1, 0, 0], [0, 1, 5.0], [0, 0, 1]])
    across = np.array([[1, 0, 2.0], [0, 1, 0], [0, 0, 1]])
    assert outline_offset(along, truth, corners, 320, 180) < 1e-6
    assert abs(runway_error(along, truth, corners, 320, 180) - 5.0) < 1e-6
    assert abs(outline_offset(across, truth, corners, 320, 180) - 2.0) < 1e-5
    assert outline_offset(None, truth, corners, 320, 180) == math.inf
    # a runway that fills the frame below its far end: the frame's corners are no runway vertices,
    # only the far threshold's edge counts
    wide = np.array([[-200.0, 100.0], [520.0, 100.0], [520.0, 900.0], [-200.0, 900.0]])
    down = np.array([[1, 0, 0], [0, 1, 2.0], [0, 0, 1]])
    assert outline_offset(truth, truth, wide, 320, 180) < 1e-9
    assert outline_offset(across, truth, wide, 320, 180) < 1e-9  # along the threshold's own edge
    assert abs(outline_offset(down, truth, wide, 320, 180) - 2.0) < 1e-9


def test_benchmark_scale_at_the_outline_and_aim_point_error():
    """The reference-pixel size of the outline's error grows along the approach (a scaling by 2
    is 2 frame px per reference px); the aim-point error is the shift of the aim point."""
    from uavtune.benchmarks.runway_bench import aim_error, outline_scale
    from uavtune.synth.approach import camera_for, truth_h, whole_approach

    spec = whole_approach(3, width=320, height=180, n_frames=10)
    K, ref = camera_for(spec).K, nominal_pose(spec, spec.ref_distance_m)
    corners = project(K, ref, runway_points(spec)["corners"])
    path = poses(spec)
    first, last = truth_h(K, ref, path[0]), truth_h(K, ref, path[-1])
    assert outline_scale(first, corners, 320, 180) < 2.0 < 10.0 < outline_scale(last, corners, 320, 180)
    sc = np.diag([2.0, 2.0, 1.0])
    assert abs(outline_scale(sc @ first, corners, 640, 360) - 2.0 * outline_scale(first, corners, 320, 180)) < 1e-6
    td = project(K, ref, runway_points(spec)["touchdown"])[0]
    shift = np.array([[1, 0, 0.0], [0, 1, -1.5], [0, 0, 1.0]])
    assert abs(aim_error(shift @ last, last, td) - 1.5) < 1e-9 and aim_error(None, last, td) == math.inf


def test_the_runway_is_drawn_after_the_threshold_is_passed():
    """Past the threshold the outline is the part of the runway in view (against the truth's
    clipped outline), the threshold is gone and the touchdown point is still mapped."""
    from uavtune.pipelines.runway.geometry import map_runway, visible_polygon
    from uavtune.synth.approach import camera_for, truth_h, whole_approach

    spec = whole_approach(3, width=320, height=180, n_frames=10)
    K, ref = camera_for(spec).K, nominal_pose(spec, spec.ref_distance_m)
    P = lambda a: project(K, ref, a).tolist()  # noqa: E731
    rp = runway_points(spec)
    rw = runway_from_dict(
        {
            "reference_size": [320, 180],
            "corners": P(rp["corners"]),
            "touchdown": P(rp["touchdown"])[0],
            "threshold": P(rp["threshold"]),
            "centreline": P(rp["centreline"]),
        }
    )
    pose = poses(spec)[-1]
    assert pose.C[0] > 0  # past the threshold
    Ht = truth_h(K, ref, pose)
    m = map_runway(Ht, rw, 320, 180)
    assert m is not None and m.threshold is None and m.extended is None
    assert np.allclose(m.outline, visible_polygon(Ht, rw.corners, 320, 180))
    assert np.allclose(m.touchdown, project(K, pose, rp["touchdown"])[0], atol=1e-6)
    # the centreline runs from the far end to the image border, on the true centreline
    far = project(K, pose, rp["centreline"][:1])[0]
    assert np.allclose(m.centreline[0], far, atol=1e-6)
    end = m.centreline[1]
    assert min(end[0], end[1], 319 - end[0], 179 - end[1]) < 1e-6
    g = np.linalg.inv(K @ pose.R_wc.T @ np.column_stack(([1.0, 0, 0], [0.0, 1, 0], -pose.C)))
    q = g @ np.array([end[0], end[1], 1.0])
    assert abs(q[1] / q[2]) < 1e-6  # on the ground line Y = 0


def test_benchmark_corners_in_view_counts_only_the_corners_the_frame_shows():
    """The runway's own corners: at first sight all four count (a shift is its size); at the
    flare the threshold is behind the camera and only the far corners count, so an error put on
    the threshold alone does not show; a corner outside the image does not count either."""
    from uavtune.benchmarks.runway_bench import corners_in_view
    from uavtune.synth.approach import camera_for, truth_h, whole_approach

    spec = whole_approach(3, width=320, height=180, n_frames=10)
    K, ref = camera_for(spec).K, nominal_pose(spec, spec.ref_distance_m)
    corners = project(K, ref, runway_points(spec)["corners"])
    path = poses(spec)
    first, last = truth_h(K, ref, path[0]), truth_h(K, ref, path[-1])
    shift = np.array([[1, 0, 0.7], [0, 1, 0], [0, 0, 1.0]])
    assert abs(corners_in_view(shift @ first, first, corners, 320, 180) - 0.7) < 1e-6
    assert corners_in_view(None, first, corners, 320, 180) == math.inf
    # at the flare the threshold is behind the camera: a scaling about the image centre is
    # measured at the far corners alone (by hand: each one's distance from the centre, times 0.01)
    w = np.asarray(corners, float) @ last[2, :2] + last[2, 2]
    assert (w[:2] <= 0).all() and (w[2:] > 0).all()
    grow = np.array([[1.01, 0, -0.01 * 159.5], [0, 1.01, -0.01 * 89.5], [0, 0, 1.0]])
    far = transfer(last, corners[2:])
    expect = float(np.mean(0.01 * np.linalg.norm(far - [159.5, 89.5], axis=1)))
    assert abs(corners_in_view(grow @ last, last, corners, 320, 180) - expect) < 1e-9
    # a frame that shows no corner
    off = np.array([[1, 0, 5000.0], [0, 1, 0], [0, 0, 1.0]]) @ first
    assert math.isnan(corners_in_view(first, off, corners, 320, 180))
    # corners just left of the frame count only with ``beyond`` that far
    dx = -float(transfer(first, corners)[:, 0].max()) - 10.0
    left = np.array([[1, 0, dx], [0, 1, 0], [0, 0, 1.0]]) @ first
    assert math.isnan(corners_in_view(shift @ left, left, corners, 320, 180))
    assert abs(corners_in_view(shift @ left, left, corners, 320, 180, beyond=400) - 0.7) < 1e-6


def test_benchmark_refuses_a_bad_whole_approach_shape(capsys):
    from uavtune.benchmarks.runway_bench import main as bench

    base = ["--skip-oxford", "--skip-approach"]
    for extra, expect in (
        (["--size", "big"], "--size 'big'"),
        (["--frames", "1"], "--frames 1"),
        (["--start", "20"], "--start 20"),
        (["--terrain", "mars"], "--terrain 'mars'"),
        (["--terrain", "arid,mars"], "--terrain 'mars'"),
    ):
        assert bench([*base, *extra]) == 2
        err = capsys.readouterr().err.strip()
        assert expect in err and len(err.splitlines()) == 1, err


def test_benchmark_whole_approaches_of_another_size_and_start_run_every_seed(capsys):
    """Two seeds at a small size: every seed's approach is rendered at the size asked for and
    from the start asked for (the second seed once got the first one's last estimate as its height)."""
    from uavtune.benchmarks.runway_bench import whole

    whole(False, seeds=(3, 4), frames=2, start=700.0, size=(192, 108))
    out = capsys.readouterr().out
    assert "Whole approaches (192 x 108, 2 frames each" in out
    for sd in (3, 4):
        line = next(x for x in out.splitlines() if x.strip().startswith(f"seed {sd}:"))
        assert "700 -> " in line
    for m in ("ncc", "orb"):  # the verdict against the targets, on the runway's corners
        assert re.search(
            rf"^  {m}: runway corners in view median (?:[0-9.]+|inf) px, \d+% within 3 px, "
            r"estimate \d+%: (met|NOT met)",
            out,
            re.M,
        )


@pytest.mark.parametrize("terrain", ["arid", "snow"])
def test_each_terrain_keeps_the_truth_and_is_tracked_within_a_pixel(terrain):
    """The same approach over another terrain: the truth is the same plane mapping (the terrain
    changes only the ground's looks), the ground looks different from the farmland's, and the
    pipeline with its defaults holds it as it holds the farmland (corner error median under 1 px,
    every frame under 3 px, as the farmland test above)."""
    import dataclasses

    spec = dataclasses.replace(SPEC, terrain=terrain)
    r, base = ApproachRenderer(spec), ApproachRenderer(SPEC)
    for i in (0, 7):
        assert np.allclose(r.truth_h(i), base.truth_h(i))
    ref, ref0 = r.reference(), base.reference()
    ground = slice(SPEC.height // 2 + 20, SPEC.height)  # below the horizon
    assert np.abs(ref[ground].astype(float).mean((0, 1)) - ref0[ground].astype(float).mean((0, 1))).max() > 20
    rw = runway_from_dict(r.runway_json())
    pipe = pipelines.get_pipeline("runway")({}, Context(camera=r.camera, extra={"reference": ref, "runway": rw}))
    errs = []
    for i in range(spec.n_frames):
        res = pipe.step(Frame(i, i / spec.fps, r.render(i)))
        assert res.ok, (terrain, i, res.note)
        errs.append(corner_error(res.H, r.truth_h(i), rw.corners))
    assert np.median(errs) < 1.0 and max(errs) < 3.0, errs


def test_an_unknown_terrain_is_refused_by_the_spec():
    import dataclasses

    with pytest.raises(ValueError, match="terrain='moon': expected one of farmland, arid, snow"):
        dataclasses.replace(SPEC, terrain="moon").validate()
