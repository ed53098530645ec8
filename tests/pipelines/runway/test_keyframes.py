"""Tracking through a large scale change against one reference (key-frames), and re-acquisition
after a loss, on a generated zoom with exact truth: a fine texture seen from 4x closer than in
the reference (the frames show the texture's detail, not the reference blown up)."""

import math

import cv2
import numpy as np
import pytest

import uavtune.pipelines as pipelines
from uavtune.pipelines.base import Context, Frame
from uavtune.pipelines.runway.anchors import local_scale
from uavtune.pipelines.runway.homography import transfer

W, H, S = 320, 200, 4  # the texture is S times finer than the reference
CORNERS = np.array([[0, 0], [W - 1, 0], [W - 1, H - 1], [0, H - 1]], float)


def frame_error(Hm: np.ndarray, Ht: np.ndarray) -> float:
    """Mean distance (frame px) at the frame's four corners between the estimate and the truth:
    the reference points the frame's corners show (by the truth), mapped by both."""
    pts = transfer(np.linalg.inv(Ht), CORNERS)
    return float(np.linalg.norm(transfer(Hm, pts) - CORNERS, axis=1).mean())


def _texture(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    w, h = W * S, H * S
    acc = np.zeros((h, w), np.float32)
    for o in (4, 8, 16, 32, 64, 128):
        g = rng.random((h // o + 2, w // o + 2)).astype(np.float32)
        acc += cv2.resize(g, (w, h), interpolation=cv2.INTER_CUBIC) * o
    return cv2.cvtColor(cv2.normalize(acc, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8), cv2.COLOR_GRAY2BGR)


def zoom(n: int = 30, seed: int = 31, blank: range = range(0)):
    """(reference, frames, truth H per frame): zoom 1 -> 4 in a geometric progression, with an
    8 deg rotation and a drift of the centre; frames in ``blank`` are black."""
    big = _texture(seed)
    ref = cv2.resize(big, (W, H), interpolation=cv2.INTER_AREA)
    r2b = np.array([[S, 0, 0.5 * S - 0.5], [0, S, 0.5 * S - 0.5], [0, 0, 1.0]])  # reference px -> texture px
    frames, truth = [], []
    for i in range(n):
        z = 4.0 ** (i / (n - 1))
        a = math.radians(8.0 * i / (n - 1))
        c, s = math.cos(a), math.sin(a)
        centre = np.array([[1, 0, W / 2 + 20 * i / (n - 1)], [0, 1, H / 2 - 10 * i / (n - 1)], [0, 0, 1.0]])
        f2r = centre @ np.array([[c / z, -s / z, 0], [s / z, c / z, 0], [0, 0, 1.0]])
        f2r = f2r @ np.array([[1, 0, -W / 2], [0, 1, -H / 2], [0, 0, 1.0]])  # frame px -> reference px
        img = cv2.warpPerspective(big, np.linalg.inv(r2b @ f2r), (W, H), flags=cv2.INTER_AREA)
        frames.append(np.zeros_like(img) if i in blank else img)
        truth.append(np.linalg.inv(f2r))
    return ref, frames, truth


@pytest.fixture(scope="module")
def sequence():
    return zoom()


@pytest.mark.parametrize("matcher", ["ncc", "orb"])
def test_four_times_scale_change_is_tracked_within_a_pixel(sequence, matcher):
    ref, frames, truth = sequence
    pipe = pipelines.get_pipeline("runway")({"matcher": matcher}, Context(extra={"reference": ref}))
    errs = []
    for i, img in enumerate(frames):
        res = pipe.step(Frame(i, i / 30, img))
        assert res.ok, f"frame {i}: {res.note}"
        errs.append(frame_error(res.H, truth[i]))
        # the scale readout: the frame's linear scale against the reference at its centre
        centre = np.array([(W - 1) / 2, (H - 1) / 2])
        assert res.scale == pytest.approx(local_scale(truth[i], centre), rel=0.01)
    assert res.scale == pytest.approx(4.0, rel=0.01)
    assert res.keyframe > 0  # the last frames are matched against a key-frame, not the reference
    assert max(errs) < 1.0 and errs[-1] < 1.0


@pytest.mark.parametrize("matcher", ["ncc", "orb"])
def test_error_splits_into_the_matching_and_the_key_frame(sequence, matcher):
    """Each result carries its key-frame's own H: with that H replaced by the exact truth, what is
    left is the error of the frame's matches against the key-frame, which on the zoom is a
    fraction of the total (the chain's hand-overs carry the rest)."""
    ref, frames, truth = sequence
    pipe = pipelines.get_pipeline("runway")({"matcher": matcher}, Context(extra={"reference": ref}))
    results = [pipe.step(Frame(i, i / 30, img)) for i, img in enumerate(frames)]
    assert results[0].keyframe == -1 and results[0].keyframe_H is None
    on_key = [(i, r) for i, r in enumerate(results) if r.keyframe >= 0]
    assert len(on_key) >= 10
    for i, r in on_key:
        assert r.keyframe < i
        own = frame_error(r.keyframe_H, truth[r.keyframe])  # the key-frame's own error, in its pixels
        alone = frame_error(r.H @ np.linalg.inv(r.keyframe_H) @ truth[r.keyframe], truth[i])
        assert own < 1.0 and alone < 0.15, f"frame {i}: key-frame {r.keyframe} own {own:.3f}, matching {alone:.3f}"
    # the same key-frame index always carries the same H
    by_key = {}
    for _, r in on_key:
        assert np.allclose(by_key.setdefault(r.keyframe, r.keyframe_H), r.keyframe_H)


def test_without_key_frames_the_zoom_is_lost(sequence):
    """The same zoom against the reference alone: the estimate is lost before 4x (so the test
    above measures what the key-frames do)."""
    ref, frames, _ = sequence
    pipe = pipelines.get_pipeline("runway")({"keyframes": False}, Context(extra={"reference": ref}))
    oks = [pipe.step(Frame(i, i / 30, img)).ok for i, img in enumerate(frames)]
    assert not oks[-1]


def test_blank_frames_then_re_acquisition_within_three_frames():
    ref, frames, truth = zoom(blank=range(10, 15))
    pipe = pipelines.get_pipeline("runway")({}, Context(extra={"reference": ref}))
    results = [pipe.step(Frame(i, i / 30, img)) for i, img in enumerate(frames)]
    assert all(r.ok for r in results[:10])
    assert not any(r.ok for r in results[10:15])
    assert all(r.mode == "re-acquire" for r in results[11:15])
    back = [i for i in range(15, 18) if results[i].ok]
    assert back, "no estimate within 3 frames after the blank run"
    first = back[0]
    assert results[first].mode == "re-acquire"
    for i in range(first, len(frames)):
        assert results[i].ok and frame_error(results[i].H, truth[i]) < 1.0


def test_local_scale_of_a_known_homography():
    Hs = np.diag([3.0, 3.0, 1.0])
    assert local_scale(Hs, np.array([10.0, 20.0])) == pytest.approx(3.0)
    # a perspective H: the scale is sqrt |det J| of the mapping, checked by finite differences
    Hp = np.array([[1.1, 0.05, 3.0], [-0.02, 0.9, 5.0], [2e-4, 1e-3, 1.0]])
    x, eps = np.array([40.0, 60.0]), 1e-4

    def f(p):
        v = Hp @ np.array([p[0], p[1], 1.0])
        return v[:2] / v[2]

    J = np.column_stack(
        [(f(x + [eps, 0]) - f(x - [eps, 0])) / (2 * eps), (f(x + [0, eps]) - f(x - [0, eps])) / (2 * eps)]
    )
    assert local_scale(Hp, x) == pytest.approx(math.sqrt(abs(np.linalg.det(J))), rel=1e-6)


def test_overlay_and_readouts_tell_key_frames_and_re_acquisition():
    from uavtune.families.runway import anchor_text, draw_runway, readouts

    ref, frames, truth = zoom(blank=range(10, 15))
    pipe = pipelines.get_pipeline("runway")({}, Context(extra={"reference": ref}))
    results = [pipe.step(Frame(i, i / 30, img)) for i, img in enumerate(frames)]
    assert anchor_text(results[0]).startswith("scale x1.00")  # the reference itself: only the scale
    lost, back, last = results[12], results[15], results[-1]
    assert anchor_text(lost).startswith("re-acquiring")
    assert anchor_text(back).startswith("re-acquired")
    assert f"key-frame {last.keyframe}" in anchor_text(last) and "scale x4.00" in anchor_text(last)
    r = readouts(last)
    assert r["scale vs reference (x)"] == pytest.approx(4.0, rel=0.01)
    assert r["matched against"] == f"key-frame {last.keyframe}"
    assert readouts(results[0])["matched against"] == "reference"
    # the HUD line is drawn: the overlay differs from one drawn without it
    a = draw_runway(frames[-1].copy(), last)
    last.keyframe, last.scale = -1, None
    b = draw_runway(frames[-1].copy(), last)
    assert np.any(a != b)


def _grey(img: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)


def test_tracked_frames_use_the_tracking_patch_and_median(sequence):
    """A key-frame (an anchor of tracked frames) is the frame's grey through the tracking mode's
    median filter, and the reference as an anchor of tracked frames is filtered the same way;
    the frames are matched with that grey (the zoom is still held within a pixel)."""
    ref, frames, truth = sequence
    over = {"track_median_kernel": 5, "track_patch": 15}
    pipe = pipelines.get_pipeline("runway")(over, Context(extra={"reference": ref}))
    seen = {}
    for i, img in enumerate(frames):
        res = pipe.step(Frame(i, i / 30, img))
        assert res.ok and frame_error(res.H, truth[i]) < 1.0, f"frame {i}: {res.note}"
        a = pipe._anchor
        if a is not None:
            seen[a.index] = a
    assert len(seen) >= 3
    for k, a in seen.items():
        assert np.array_equal(a.gray, cv2.medianBlur(_grey(frames[k]), 5)), f"key-frame {k}"
    tracked_ref = pipe._track_reference(pipe._reference(), pipe._mode_params(True))
    assert np.array_equal(tracked_ref.gray, cv2.medianBlur(_grey(ref), 5))
    # corners of every anchor leave room for the tracking patch (half of 15, + 1) at the border
    for a in (*seen.values(), tracked_ref):
        assert a.pts[:, 0].min() >= 8 and a.pts[:, 0].max() <= W - 9


def test_a_single_image_does_not_depend_on_the_tracking_settings(sequence):
    """Acquisition (no prediction: a single image, the first frame of a video) matches with
    ``patch`` and ``median_kernel`` alone."""
    ref, frames, _ = sequence
    out = []
    for over in ({}, {"track_patch": 5, "track_median_kernel": 9}):
        pipe = pipelines.get_pipeline("runway")(over, Context(extra={"reference": ref}))
        out.append(pipe.step(Frame(3, 0.1, frames[3])))
    assert out[0].ok and out[0].mode == "acquire"
    assert np.array_equal(out[0].H, out[1].H) and out[0].n_inliers == out[1].n_inliers
    pipe = pipelines.get_pipeline("runway")({"median_kernel": 5}, Context(extra={"reference": ref}))
    assert not np.array_equal(pipe.step(Frame(3, 0.1, frames[3])).H, out[0].H)  # while patch and median do count


def test_the_edges_view_keeps_the_pre_processing_median_while_tracking(sequence):
    ref, frames, _ = sequence
    pipe = pipelines.get_pipeline("runway")({"median_kernel": 5}, Context(extra={"reference": ref}))
    pipe.want = {"edges"}
    for i in range(3):
        res = pipe.step(Frame(i, i / 30, frames[i]))
    assert res.mode == "track"
    expect = cv2.Canny(cv2.medianBlur(_grey(frames[2]), 5), 50.0, 150.0, L2gradient=True)
    assert np.array_equal(res.intermediates["edges"], expect)
