"""groundspeed.corners against independent truth: images warped by known similarities."""

import math

import cv2
import numpy as np
import pytest

import uavtune.pipelines as pipelines
from uavtune.pipelines.base import Context, Frame
from uavtune.pipelines.camera import CameraModel, level_from_camera
from uavtune.pipelines.groundspeed.common import lsq_similarity as _lsq_similarity

W, H = 640, 360


@pytest.fixture(scope="module")
def texture():
    rng = np.random.default_rng(7)
    n = 2400
    tex = np.zeros((n, n), np.float32)
    for o in (6, 12, 24, 48, 96):  # no energy near Nyquist: warped views are true shifts
        g = rng.random((n // o + 2, n // o + 2)).astype(np.float32)
        tex += cv2.resize(g, (n, n), interpolation=cv2.INTER_CUBIC) * o
    return cv2.normalize(tex, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)


def view(tex, centre, angle_deg=0.0, scale=1.0, cam=None):
    """The image of a nadir camera whose principal point looks at texture point ``centre``."""
    cx, cy = (W - 1) / 2, (H - 1) / 2
    if cam is not None:
        cx, cy = cam.cx, cam.cy
    M = cv2.getRotationMatrix2D((float(centre[0]), float(centre[1])), angle_deg, scale)
    M[:, 2] += [cx - centre[0], cy - centre[1]]
    return cv2.warpAffine(tex, M, (W, H), flags=cv2.INTER_CUBIC), M


def periodic_texture(h=512, w=1024, seed=3):
    """A band-limited periodic texture defined by its spectrum, so Fourier shifts are exact."""
    rng = np.random.default_rng(seed)
    fy = np.fft.fftfreq(h)[:, None]
    fx = np.fft.fftfreq(w)[None, :]
    r = np.hypot(fx, fy)
    amp = np.where((r > 0) & (r < 0.2), 1.0 / np.maximum(r, 1e-3) ** 1.2, 0.0)
    spec = amp * np.exp(2j * np.pi * rng.random((h, w)))
    img = np.real(np.fft.ifft2(spec))
    return np.fft.fft2((img - img.mean()) / img.std() * 40.0 + 128.0)


def fourier_view(spec, shift):
    """A WxH crop of the periodic texture moved by a sub-pixel ``shift``, exactly.

    warpAffine is not used for this truth: its interpolation kernels are not exact shift
    operators and move the content by up to ~0.05 px more or less than asked."""
    h, w = spec.shape
    fy = np.fft.fftfreq(h)[:, None]
    fx = np.fft.fftfreq(w)[None, :]
    moved = np.real(np.fft.ifft2(spec * np.exp(-2j * np.pi * (fx * shift[0] + fy * shift[1]))))
    return np.clip(moved[:H, :W], 0, 255)


def run(frames, cam, alt, **params):
    pipe = pipelines.get_pipeline("groundspeed.corners")(params, Context(camera=cam, altitude_m=alt))
    return [pipe.step(f) for f in frames]


def test_pure_shift_gives_metric_velocity():
    spec = periodic_texture()
    cam = CameraModel.from_hfov(W, H, 60.0)
    alt, fps = 30.0, 25.0
    d = np.array([3.4, -5.7])  # px the vehicle moves per frame in image axes
    # the scene moves by -d; float images keep the sub-pixel content (no 8-bit rounding)
    frames = [Frame(i, i / fps, np.round(fourier_view(spec, -d * i)).astype(np.uint8)) for i in range(8)]
    res = run(frames, cam, alt)
    assert not res[0].ok
    gsd = alt / cam.f_px
    for r in res[1:]:
        assert r.ok
        # the vehicle moves +d in image axes (no rotation): velocity = d * gsd * fps
        # tolerance: 0.03 px per frame, LK's precision on 8-bit frames (measured ~0.01 px)
        tol = 0.03 * gsd * fps
        assert r.vx_mps == pytest.approx(d[0] * gsd * fps, abs=tol)
        assert r.vy_mps == pytest.approx(d[1] * gsd * fps, abs=tol)
        assert r.heading_deg == pytest.approx(math.degrees(math.atan2(d[0], -d[1])), abs=0.5)
        assert r.quality > 200 and r.n_points > 50


def test_yaw_and_altitude_change_do_not_leak_into_translation(texture):
    """Rotation about the image centre and a scale change with the vehicle still: no speed."""
    cam = CameraModel.from_hfov(W, H, 60.0)
    frames = []
    for i in range(6):
        img, _ = view(texture, (1200.0, 1200.0), angle_deg=0.8 * i, scale=1.0 + 0.01 * i, cam=cam)
        frames.append(Frame(i, i / 30.0, img))
    res = run(frames, cam, 40.0)
    for r in res[1:]:
        assert r.ok
        assert abs(r.flow_px[0]) < 0.02 and abs(r.flow_px[1]) < 0.02
        assert r.rotation_deg == pytest.approx(-0.8, abs=0.01)  # OpenCV's angle is counter-clockwise
        assert r.scale == pytest.approx((1 + 0.01 * r.frame) / (1 + 0.01 * (r.frame - 1)), abs=1e-4)


def test_rotation_plus_shift_translation_is_read_at_principal_point(texture):
    cam = CameraModel.from_hfov(W, H, 60.0)
    d = np.array([4.0, 2.5])  # with a rotation every pixel has another fraction: quantization averages out
    frames, Ms = [], []
    for i in range(6):
        img, M = view(texture, np.array([1200.0, 1200.0]) + d * i, angle_deg=1.5 * i, cam=cam)
        frames.append(Frame(i, i / 30.0, img))
        Ms.append(M)
    res = run(frames, cam, 40.0)
    for r in res[1:]:
        expected_scene = Ms[r.frame][:, :2] @ (-d)  # texture motion seen in the current axes
        assert r.flow_px == pytest.approx(tuple(expected_scene), abs=0.03)


def test_large_motion_is_rescued(texture):
    """A 25 % of the frame shift (photo pairs): plain LK would lose it."""
    cam = CameraModel.from_hfov(W, H, 60.0)
    d = np.array([0.0, -0.25 * H])
    frames = [Frame(i, float(i), view(texture, np.array([1200.0, 1200.0]) + d * i)[0]) for i in range(3)]
    res = run(frames, cam, 40.0)
    for r in res[1:]:
        assert r.ok
        assert r.flow_px == pytest.approx((0.0, 0.25 * H), abs=0.1)


def test_featureless_frames_give_no_estimate():
    cam = CameraModel.from_hfov(W, H, 60.0)
    flat = np.full((H, W), 128, np.uint8)
    res = run([Frame(i, i / 30, flat) for i in range(3)], cam, 40.0)
    assert all(not r.ok for r in res)
    assert all(r.quality == 0 for r in res)
    assert res[-1].note


def test_gsd_and_hfov():
    cam = CameraModel.from_hfov(1000, 500, 90.0)
    assert cam.fx == pytest.approx(500.0)  # tan(45 deg) = 1
    assert cam.gsd_m(50.0) == pytest.approx(0.1)
    # the footprint width at 50 m with a 90 deg field of view is 100 m = 1000 px * 0.1 m
    assert cam.width * cam.gsd_m(50.0) == pytest.approx(2 * 50.0 * math.tan(math.radians(45)))


def test_level_rotation_conventions():
    # nose up: a rigidly mounted nadir camera looks forward (level -y)
    axis = level_from_camera(0.0, 10.0) @ np.array([0.0, 0.0, 1.0])
    assert axis[1] == pytest.approx(-math.sin(math.radians(10)))
    # right side down: the camera looks to the left (level -x)
    axis = level_from_camera(10.0, 0.0) @ np.array([0.0, 0.0, 1.0])
    assert axis[0] == pytest.approx(-math.sin(math.radians(10)))


def test_lsq_similarity_matches_opencv():
    rng = np.random.default_rng(1)
    a = rng.uniform(-300, 300, (50, 2))
    ang, s, t = 0.3, 1.07, np.array([5.0, -2.0])
    R = s * np.array([[math.cos(ang), -math.sin(ang)], [math.sin(ang), math.cos(ang)]])
    b = a @ R.T + t + rng.normal(0, 0.1, a.shape)
    M = _lsq_similarity(a, b)
    ref, _ = cv2.estimateAffinePartial2D(a, b, method=cv2.LMEDS)
    assert np.allclose(M, ref, atol=5e-3)
    assert np.allclose(M[:, :2], R, atol=2e-3)


def test_parameter_validation_names_key_and_range():
    ps = pipelines.get_pipeline("groundspeed.corners").param_set()
    with pytest.raises(pipelines.ParamError, match=r"max_corners.*\[10, 3000\]"):
        ps.validate({"max_corners": 5})
    with pytest.raises(pipelines.ParamError, match="unknown parameter 'maxcorners' \\(did you mean 'max_corners'"):
        ps.validate({"maxcorners": 50})
    with pytest.raises(pipelines.ParamError) as e:
        ps.validate({"zzz": 50})
    assert "did you mean" not in str(e.value)
    with pytest.raises(pipelines.ParamError, match="global_init"):
        ps.validate({"global_init": "sift"})
    assert ps.parse_overrides(["max_corners=50", "rescue=false"]) == {"max_corners": 50, "rescue": False}


def test_distortion_round_trip_against_opencv_projection():
    cam = CameraModel(960, 540, 700.0, 705.0, 481.0, 268.0, (-0.12, 0.03, 0.001, -0.0005, 0.0))
    xy = np.random.default_rng(0).uniform(-0.6, 0.6, (200, 2))
    ref, _ = cv2.projectPoints(np.column_stack((xy, np.ones(len(xy)))), np.zeros(3), np.zeros(3), cam.K, cam.D)
    assert np.allclose(cam.project_normalized(xy), ref.reshape(-1, 2), atol=1e-9)
    assert np.allclose(cam.normalize(ref.reshape(-1, 2)), xy, atol=1e-9)


def test_tails_are_aligned_with_track_ids(texture):
    cam = CameraModel.from_hfov(W, H, 60.0)
    d = np.array([2.0, 1.0])
    frames = [
        Frame(i, i / 30.0, view(texture, np.array([1200.0, 1200.0]) + d * i, angle_deg=0.3 * i)[0]) for i in range(6)
    ]
    res = run(frames, cam, 40.0, tail_length=3)
    r = res[-1]
    assert len(r.tails) == len(r.track_ids) == len(r.points)
    for tail, pt in zip(r.tails, r.points):
        assert np.allclose(tail[-1], pt)
        assert 1 <= len(tail) <= 4
    assert max(len(t) for t in r.tails) == 4


def test_tail_store_matches_a_deque_per_track():
    """TailStore (one float32 block for all tails) against a plain model, a deque of
    the last `width` positions per track: random appends, new and dropped tracks, more than the
    initial 64 rows, width changes that keep the newest positions, and tails that do not change
    when the store does."""
    from collections import deque

    from uavtune.pipelines.groundspeed.common import TailStore

    rng = np.random.default_rng(3)
    store, model, width = TailStore(4), {}, 4
    handed, next_id = [], 0
    for step in range(120):
        if step % 37 == 36:  # the GUI's tail_length slider moved
            width = int(rng.integers(1, 9))
            store.set_width(width)
            model = {i: deque(d, maxlen=width) for i, d in model.items()}
        born = int(rng.integers(0, 40))  # new tracks (ids are unique, as the tracker's)
        live = sorted(model) + list(range(next_id, next_id + born))
        next_id += born
        ids = [i for i in live if rng.random() < 0.9]
        xy = rng.normal(size=(len(ids), 2)).astype(np.float32) * 100
        store.append(ids, xy)
        for i, p in zip(ids, xy):
            model.setdefault(i, deque(maxlen=width)).append(p.copy())
        got = store.tails(ids)
        for i, t in zip(ids, got):
            assert t.dtype == np.float32 and np.array_equal(t, np.array(model[i], np.float32).reshape(-1, 2))
        # the block form the recorder takes: row k's first counts[k] positions are tail k
        assert got.counts.tolist() == [len(t) for t in got] and got.block.shape[:2] == (len(ids), width)
        assert all(np.array_equal(got.block[k, :c], t) for k, (c, t) in enumerate(zip(got.counts, got)))
        handed.append((got, [np.array(model[i], np.float32).reshape(-1, 2) for i in ids]))
        keep = [i for i in ids if rng.random() < 0.8]
        store.keep_only(keep)
        model = {i: model[i] for i in keep}
        assert len(store) == len(model) and all(i in store for i in keep)
        probe = np.array(ids[:5] + [next_id + 7], np.int64)
        assert store.missing(probe) == [k for k, i in enumerate(probe.tolist()) if i not in model]
    assert max(len(g) for g, _ in handed) > 64  # the block grew
    for got, want in handed:  # earlier tails unchanged
        assert all(np.array_equal(g, w) for g, w in zip(got, want))
    assert store.tails([999999])[0].shape == (0, 2)
