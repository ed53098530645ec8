"""groundspeed.edges: known image motions in, the matching velocity out.

The test frames are views of one textured ground image (grey rectangles and ellipses on a smooth
background, blurred), warped by known similarities / homographies. They are rendered at 4x
resolution and area-averaged down, which is how a camera integrates light: plain bilinear warping
at 1x would blur every frame by a different, shift-dependent amount.

Tolerances. The sub-pixel refinement is unbiased to about 0.01 px on such frames (measured on
shifts with fractional parts 0 .. 0.5, where a parabolic fit of the NCC peak is off by up to 0.06 px),
and 50+ regions average their noise, so a translation is asserted to 0.03 px -- 1 % of the
3.4 px shift, 1/30 of a pixel. Rotation and scale come from the same fit: 0.01 deg and 1e-4.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

import uavtune.pipelines as pipelines
from uavtune.pipelines.base import Context, Frame, Telemetry
from uavtune.pipelines.camera import CameraModel, level_from_camera
from uavtune.pipelines.groundspeed.edges import CONTRAST_GAIN_RANGE, EdgesGroundSpeed, contrast_gain, hist_similarity
from uavtune.pipelines.params import ParamError

W, H = 640, 480
UP = 4
ALT = 50.0
FPS = 30.0
DT = 1.0 / FPS
# a principal point away from the image centre: "the translation at the principal point" must use it
CAM = CameraModel(W, H, 520.0, 520.0, 300.0, 255.0)
TOL_PX = 0.03


def _texture(h: int = 1100, w: int = 1400, seed: int = 7) -> np.ndarray:
    rng = np.random.default_rng(seed)
    img = np.full((h, w), 120, np.float32)
    img += cv2.resize(rng.normal(0, 20, (h // 50, w // 50)).astype(np.float32), (w, h), interpolation=cv2.INTER_CUBIC)
    for _ in range(h * w // 1200):
        x, y = int(rng.integers(0, w)), int(rng.integers(0, h))
        g = float(rng.integers(10, 245))
        if rng.random() < 0.5:
            cv2.rectangle(img, (x, y), (x + int(rng.integers(4, 36)), y + int(rng.integers(4, 36))), g, -1)
        else:
            cv2.ellipse(
                img,
                (x, y),
                (int(rng.integers(3, 18)), int(rng.integers(3, 18))),
                float(rng.integers(0, 180)),
                0,
                360,
                g,
                -1,
            )
    img = cv2.GaussianBlur(img, (0, 0), 1.0)
    return np.clip(img, 0, 255).astype(np.uint8)


@pytest.fixture(scope="module")
def tex_hi() -> np.ndarray:
    return cv2.resize(_texture(), None, fx=UP, fy=UP, interpolation=cv2.INTER_CUBIC)


def _sim(theta_deg: float = 0.0, s: float = 1.0) -> np.ndarray:
    c, sn = math.cos(math.radians(theta_deg)), math.sin(math.radians(theta_deg))
    return s * np.array([[c, -sn], [sn, c]])


def _view(
    tex_hi: np.ndarray,
    S: np.ndarray,
    o: tuple[float, float],
    R: np.ndarray | None = None,
    w: int = W,
    h: int = H,
    cam: CameraModel = CAM,
) -> np.ndarray:
    """Frame whose (levelled) pixel p shows texture point S (p - c) + o; R tilts the camera
    (levelled ray = R camera ray). Rendered at UP x and area-averaged (pixel-centre convention)."""
    A = np.eye(3)
    A[:2, :2] = S
    A[:2, 2] = np.asarray(o) - S @ np.array([cam.cx, cam.cy])
    Hm = A if R is None else A @ cam.K @ R @ np.linalg.inv(cam.K)
    D = np.array([[UP, 0, (UP - 1) / 2], [0, UP, (UP - 1) / 2], [0, 0, 1.0]])  # p -> hi-res pixel
    Hh = D @ Hm @ np.linalg.inv(D)
    big = cv2.warpPerspective(
        tex_hi, Hh, (w * UP, h * UP), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_REFLECT
    )
    return cv2.cvtColor(cv2.resize(big, (w, h), interpolation=cv2.INTER_AREA), cv2.COLOR_GRAY2BGR)


O = (700.0, 550.0)  # texture point under the principal point in frame 0


def _pair(tex_hi, S1: np.ndarray, t: tuple[float, float], **kw) -> tuple[np.ndarray, np.ndarray]:
    """Frames 0 and 1 such that p1 - c = S1^-1 (p0 - c) + t (scene motion about the principal point)."""
    f0 = _view(tex_hi, np.eye(2), O, **kw)
    # S1 (p1 - c) + o1 = p0 - c + o0  with p1 - c = S1^-1 (p0 - c) + t  =>  o1 = o0 - S1 t
    o1 = np.asarray(O) - S1 @ np.asarray(t)
    f1 = _view(tex_hi, S1, tuple(o1), **kw)
    return f0, f1


def _run(frames, params=None, cam=CAM, tel=None):
    pl = EdgesGroundSpeed(params or {}, Context(camera=cam, altitude_m=ALT))
    out = []
    for i, img in enumerate(frames):
        out.append(pl.step(Frame(i, i * DT, img, None if tel is None else tel[i])))
    return pl, out


def _expected_v(t_px, f=CAM.f_px, alt=ALT, dt=DT):
    # the scene moves by t: the vehicle moves the other way, by t * altitude / f metres
    return -t_px[0] * alt / f / dt, -t_px[1] * alt / f / dt


# -- translation -------------------------------------------------------------------------------
@pytest.mark.parametrize("t", [(3.0, -2.0), (3.4, 1.7), (-7.25, 0.5)])
def test_known_shift_gives_velocity(tex_hi, t):
    f0, f1 = _pair(tex_hi, np.eye(2), t)
    pl, (r0, r1) = _run([f0, f1])
    assert not r0.ok and "first frame" in r0.note
    assert r1.ok, r1.note
    assert abs(r1.flow_px[0] - t[0]) < TOL_PX and abs(r1.flow_px[1] - t[1]) < TOL_PX, r1.flow_px
    ex = _expected_v(t)
    tol_v = TOL_PX * ALT / CAM.f_px / DT  # 0.03 px/frame in m/s
    assert abs(r1.vx_mps - ex[0]) < tol_v and abs(r1.vy_mps - ex[1]) < tol_v
    assert abs(r1.rotation_deg) < 0.01 and abs(r1.scale - 1) < 1e-4
    assert r1.dt_s == pytest.approx(DT) and r1.altitude_m == ALT
    assert r1.n_points >= 20 and r1.n_points == int(r1.inliers.sum())
    assert 0 < r1.quality <= 255
    # overlay geometry: boxes inside the image, matches move by the shift
    assert len(r1.regions) and r1.regions.shape[1] == 4 and len(r1.matches) == len(r1.inliers)
    d = r1.matches[r1.inliers, 2:] - r1.matches[r1.inliers, :2]
    assert np.allclose(np.median(d, axis=0), t, atol=0.1)
    assert set(r1.timings_ms) >= {"prefilter", "canny", "regions", "histogram", "motion"}


def test_subpixel_off_is_coarser_but_close(tex_hi):
    t = (3.4, 1.7)
    f0, f1 = _pair(tex_hi, np.eye(2), t)
    _, (_, r) = _run([f0, f1], {"subpixel": False, "fit_tol_px": 2.0})
    assert r.ok, r.note
    assert abs(r.flow_px[0] - t[0]) < 0.5 and abs(r.flow_px[1] - t[1]) < 0.5


# -- rotation and scale ---------------------------------------------------------------------------
def test_rotation_does_not_leak_into_translation(tex_hi):
    # 1.5 deg yaw about the (off-centre) principal point, plus a shift there
    theta, t = 1.5, (2.6, -4.1)
    f0, f1 = _pair(tex_hi, _sim(-theta), t)  # S1^-1 = R(theta): the scene rotates by theta
    _, (_, r) = _run([f0, f1])
    assert r.ok, r.note
    assert r.rotation_deg == pytest.approx(theta, abs=0.01)
    assert abs(r.flow_px[0] - t[0]) < TOL_PX and abs(r.flow_px[1] - t[1]) < TOL_PX, r.flow_px
    assert r.yaw_rate_dps == pytest.approx(-theta / DT, abs=0.01 / DT)  # scene rotation = -yaw change
    # pure rotation: no velocity
    f0, f1 = _pair(tex_hi, _sim(-theta), (0.0, 0.0))
    _, (_, r) = _run([f0, f1])
    assert r.ok and math.hypot(*r.flow_px) < TOL_PX


def test_scale_change_is_climb_not_speed(tex_hi):
    s, t = 1.02, (-1.8, 2.3)  # h_prev / h_cur = 1.02: descending
    f0, f1 = _pair(tex_hi, _sim(0.0, 1.0 / s), t)
    _, (_, r) = _run([f0, f1])
    assert r.ok, r.note
    assert r.scale == pytest.approx(s, abs=1e-4)
    assert abs(r.flow_px[0] - t[0]) < TOL_PX and abs(r.flow_px[1] - t[1]) < TOL_PX, r.flow_px
    assert r.climb_mps == pytest.approx(ALT * (1 - s) / DT, rel=0.01)  # negative: descending


# -- attitude ---------------------------------------------------------------------------------------
def test_roll_pitch_are_levelled(tex_hi):
    t = (2.2, -3.3)
    att = [(2.5, -1.5), (-1.0, 2.0)]  # roll, pitch per frame (degrees)
    Rs = [level_from_camera(*a) for a in att]
    f0 = _view(tex_hi, np.eye(2), O, R=Rs[0])
    f1 = _view(tex_hi, np.eye(2), tuple(np.asarray(O) - np.asarray(t)), R=Rs[1])
    tel = [Telemetry(altitude_m=ALT, roll_deg=a[0], pitch_deg=a[1]) for a in att]
    _, (_, r) = _run([f0, f1], tel=tel)
    assert r.ok, r.note
    assert abs(r.flow_px[0] - t[0]) < 0.05 and abs(r.flow_px[1] - t[1]) < 0.05, r.flow_px
    # without the telemetry the tilt change (~4 deg, ~30 px) is taken for motion
    _, (_, r2) = _run([f0, f1], {"gate_px": 60})
    assert not r2.ok or math.hypot(r2.flow_px[0] - t[0], r2.flow_px[1] - t[1]) > 10


# -- sequences, sizes, states ------------------------------------------------------------------------
def test_sequence_downscaled_input_and_edges_intermediate(tex_hi):
    # a 1280-wide input processed at work_width 640: metres must not change
    big = CameraModel(2 * W, 2 * H, 2 * CAM.fx, 2 * CAM.fy, 2 * CAM.cx + 0.5, 2 * CAM.cy + 0.5)
    step = np.array([1.5, -2.5])  # input px per frame
    frames = [
        _view(tex_hi, np.eye(2) * 0.5, tuple(np.asarray(O) - 0.5 * k * step), w=2 * W, h=2 * H, cam=big)
        for k in range(4)
    ]
    pl = EdgesGroundSpeed({"work_width": 640}, Context(camera=big, altitude_m=ALT))
    pl.want = {"edges"}
    res = [pl.step(Frame(i, i * DT, f)) for i, f in enumerate(frames)]
    e = res[0].intermediates["edges"]
    assert e.dtype == np.uint8 and e.shape == (2 * H, 2 * W)
    for r in res[1:]:
        assert r.ok, r.note
        assert np.allclose(r.flow_px, step, atol=2 * TOL_PX), r.flow_px  # input pixels
        ex = _expected_v(step, f=big.f_px)
        assert r.vx_mps == pytest.approx(ex[0], rel=0.02) and r.vy_mps == pytest.approx(ex[1], rel=0.02)
    assert res[1].regions[:, 0].max() > W  # boxes are in input pixels
    pl.reset()
    r = pl.step(Frame(9, 9 * DT, frames[0]))
    assert not r.ok and "first frame" in r.note


def test_flat_image_gives_no_estimate():
    flat = np.full((H, W, 3), 128, np.uint8)
    noisy = np.clip(128 + np.random.default_rng(0).normal(0, 1.5, (H, W, 3)), 0, 255).astype(np.uint8)
    _, res = _run([flat, flat, noisy, noisy])
    for r in res:
        assert not r.ok and r.note and r.vx_mps is None and r.quality == 0 and r.n_points == 0
    assert "first frame" in res[0].note
    assert "region" in res[1].note


def _faded(img: np.ndarray, k: float) -> np.ndarray:
    """The frame with its contrast multiplied by k about mid-grey (haze, a smooth field)."""
    return np.clip(128.0 + (img.astype(np.float32) - 128.0) * k, 0, 255).round().astype(np.uint8)


def test_contrast_gain_is_proportional_to_contrast(tex_hi):
    f0 = cv2.cvtColor(_view(tex_hi, np.eye(2), O), cv2.COLOR_BGR2GRAY)
    g1 = contrast_gain(f0)
    assert CONTRAST_GAIN_RANGE[0] < g1 < CONTRAST_GAIN_RANGE[1]
    for k in (0.5, 0.25):
        assert contrast_gain(_faded(f0, k)) == pytest.approx(k * g1, rel=0.1)
    assert contrast_gain(np.full((H, W), 128, np.uint8)) == CONTRAST_GAIN_RANGE[0]  # flat: the floor


def test_adaptive_thresholds_keep_low_contrast_ground(tex_hi):
    # the same motion seen at a fifth of the contrast: fixed thresholds lose the edges, the gain keeps them
    t = (3.4, 1.7)
    f0, f1 = (_faded(f, 0.2) for f in _pair(tex_hi, np.eye(2), t))
    _, (_, r_fixed) = _run([f0, f1], {"canny_adaptive": False})
    assert not r_fixed.ok and r_fixed.canny_thresholds == (40.0, 100.0)
    _, (r0, r) = _run([f0, f1])
    assert r.ok, r.note
    assert abs(r.flow_px[0] - t[0]) < 3 * TOL_PX and abs(r.flow_px[1] - t[1]) < 3 * TOL_PX
    gain = contrast_gain(cv2.GaussianBlur(cv2.cvtColor(f1, cv2.COLOR_BGR2GRAY), (5, 5), 1.2))
    assert r.canny_thresholds == pytest.approx((40.0 * gain, 100.0 * gain)) and gain < 0.5


def test_no_altitude_and_no_time_step(tex_hi):
    f0, f1 = _pair(tex_hi, np.eye(2), (3.0, 1.0))
    pl = EdgesGroundSpeed({}, Context(camera=CAM))
    pl.step(Frame(0, 0.0, f0))
    r = pl.step(Frame(1, DT, f1))
    assert not r.ok and "altitude" in r.note and r.flow_px is not None
    pl = EdgesGroundSpeed({}, Context(camera=CAM, altitude_m=ALT))
    pl.step(Frame(0, 1.0, f0))
    r = pl.step(Frame(1, 1.0, f1))
    assert not r.ok and "time" in r.note


def test_default_camera_when_none(tex_hi):
    f0, f1 = _pair(tex_hi, np.eye(2), (2.0, 2.0), cam=CameraModel.default_for(W, H))
    pl = EdgesGroundSpeed({}, Context(altitude_m=ALT))
    pl.step(Frame(0, 0.0, f0))
    r = pl.step(Frame(1, DT, f1))
    assert r.ok, r.note
    ex = _expected_v((2.0, 2.0), f=CameraModel.default_for(W, H).f_px)
    assert r.vx_mps == pytest.approx(ex[0], rel=0.02) and r.vy_mps == pytest.approx(ex[1], rel=0.02)


# -- parameters and histograms ---------------------------------------------------------------------
def test_registered_and_parameters_validated():
    cls = pipelines.get_pipeline("groundspeed.edges")
    assert cls is EdgesGroundSpeed and cls.INTERMEDIATES == ("edges",)
    ps = cls.param_set()
    assert ps.stages() == ["prefilter", "canny", "regions", "histogram", "motion"]
    assert ps.defaults()["hist_threshold"] == 0.95 and ps.defaults()["work_width"] == 960
    for bad in (
        {"canny_low": -5},
        {"hist_threshold": 1.5},
        {"hist_method": "emd"},
        {"canny_aperture": "4"},
        {"max_regions": 2.5},
        {"subpixel": "maybe"},
    ):
        key = next(iter(bad))
        with pytest.raises(ParamError, match=key):
            EdgesGroundSpeed(bad)
    pl = EdgesGroundSpeed()
    with pytest.raises(ParamError, match="gate_px"):
        pl.set_params({"gate_px": 0})
    with pytest.raises(ParamError, match="no_such_key"):
        pl.set_params({"no_such_key": 1})
    assert pl.set_params({"hist_threshold": "0.9"}) is False and pl.params["hist_threshold"] == 0.9
    assert pl.set_params({"canny_high": 150}) is True
    assert "canny_low" in ps.table()


@pytest.mark.parametrize("method", ["correl", "chisqr", "intersect", "bhattacharyya", "hellinger"])
def test_histogram_similarity_conventions(method):
    rng = np.random.default_rng(1)
    a = rng.random(32).astype(np.float32)
    a /= a.sum()
    b = rng.random(32).astype(np.float32)
    b /= b.sum()
    assert hist_similarity(a, a, method) == pytest.approx(1.0, abs=1e-5)
    s = hist_similarity(a, b, method)
    assert s < 1.0 and s == pytest.approx(hist_similarity(b, a, method), abs=1e-5)  # symmetric
    expected = {
        "correl": np.corrcoef(a, b)[0, 1],
        "chisqr": 1 - 0.5 * np.sum((a - b) ** 2 / (a + b)),
        "intersect": np.minimum(a, b).sum(),
        "bhattacharyya": np.sqrt(a * b).sum(),
        "hellinger": 1 - math.sqrt(max(0.0, 1 - np.sqrt(a * b).sum())),
    }[method]
    assert s == pytest.approx(expected, abs=1e-4)


@pytest.mark.parametrize("method", ["chisqr", "bhattacharyya"])
def test_other_histogram_methods_estimate(tex_hi, method):
    t = (3.4, 1.7)
    f0, f1 = _pair(tex_hi, np.eye(2), t)
    _, (_, r) = _run([f0, f1], {"hist_method": method})
    assert r.ok, r.note
    assert abs(r.flow_px[0] - t[0]) < TOL_PX and abs(r.flow_px[1] - t[1]) < TOL_PX


# -- a rendered flight (uavtune.synth.nadir), when it is there -----------------------------------
def test_synthetic_flight_accuracy():
    synth = pytest.importorskip("uavtune.synth.nadir", reason="uavtune.synth.nadir (the flight renderer) is not there")
    spec = synth.FlightSpec(
        n_frames=10,
        speed_mps=8.0,
        course_deg=60.0,
        yaw_rate_dps=15.0,
        alt_rate_mps=1.0,
        dist=(-0.25, 0.06, 0.0, 0.0, 0.0),
        noise_sigma=2.0,
        blur_exposure=0.3,
        roll_amp_deg=3.0,
        pitch_amp_deg=3.0,
        seed=2,
    )
    pl = EdgesGroundSpeed({}, Context(camera=synth.camera_for(spec)))
    errs = []
    for frame, truth in synth.render_flight(spec):
        r = pl.step(frame)
        if frame.index == 0:
            continue
        assert r.ok, r.note
        errs.append(math.hypot(r.vx_mps - truth["vx_mps"], r.vy_mps - truth["vy_mps"]) / truth["speed_mps"])
    assert np.median(errs) < 0.02 and max(errs) < 0.08, errs
