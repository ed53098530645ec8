"""The UAV's outline inside a loose box (``range_from = extent``): found against a plain
background, refused against texture, and the range read from it on generated scenes with truth."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from uavtune.pipelines.base import Context
from uavtune.pipelines.neighbours import Detections, Neighbours
from uavtune.pipelines.neighbours.extent import ExtentMemory, object_extent
from uavtune.synth.formation import FormationRenderer, FormationSpec


def sky_with_object(noise=2.0, seed=0):
    """A 120 x 100 sky (a gentle gradient and noise) with a dark 14 x 6 px body and two fainter
    3-px rotors at its ends, blurred: its true extent is columns 40..57, rows 47..52."""
    rng = np.random.default_rng(seed)
    img = np.tile(np.linspace(190, 205, 100, dtype=np.float32)[:, None, None], (1, 120, 3))
    img[48:52, 42:56] = (40, 40, 45)
    img[47:53, 40:43] = img[47:53, 55:58] = (90, 90, 95)
    img = cv2.GaussianBlur(img, (0, 0), 0.5) + rng.normal(0, noise, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8)


def test_the_outline_inside_a_loose_box_is_the_objects():
    img = sky_with_object()
    for box in [(30.0, 35.0, 66.0, 65.0), (36.5, 40.0, 62.0, 58.0), (25.0, 30.0, 72.0, 70.0)]:
        e = object_extent(img, box)
        assert e is not None, box
        # pixel edges: columns 40..57 -> 39.5..57.5 (18 px), rows 47..52 -> 46.5..52.5 (blur: +-1 px)
        assert abs(e[0] - 39.5) <= 1 and abs(e[2] - 57.5) <= 1 and abs(e[1] - 46.5) <= 1 and abs(e[3] - 52.5) <= 1


def test_no_outline_on_texture_off_centre_or_wider_than_the_box():
    rng = np.random.default_rng(1)
    texture = cv2.GaussianBlur(rng.uniform(0, 255, (100, 120, 3)).astype(np.float32), (0, 0), 1.5).astype(np.uint8)
    texture[48:52, 42:56] = 20
    assert object_extent(texture, (30.0, 35.0, 66.0, 65.0)) is None  # trees, terrain: the box stays
    field = np.clip(sky_with_object().astype(np.float32) - 110, 0, 255).astype(np.uint8)  # plain but dark
    assert object_extent(field, (30.0, 35.0, 66.0, 65.0)) is None
    img = sky_with_object()
    assert object_extent(img, (55.0, 20.0, 95.0, 50.0)) is None  # the object only at the box's corner
    assert object_extent(img, (45.0, 45.0, 53.0, 55.0)) is None  # the object is wider than the box
    assert object_extent(np.full((100, 120, 3), 200, np.uint8), (30.0, 35.0, 66.0, 65.0)) is None  # nothing there
    assert object_extent(img, (30.0, 35.0, 30.0, 65.0)) is None  # an empty box


def test_a_track_remembers_how_loose_its_box_is():
    m = ExtentMemory()
    box = (0.0, 0.0, 30.0, 20.0)
    assert m.width(1, box, None) == (30.0, False)  # nothing found yet: the box
    assert m.width(1, box, (10.0, 5.0, 20.0, 12.0)) == (30.0, False)  # one outline: not yet
    assert m.width(1, box, (10.0, 5.0, 19.0, 12.0)) == (30.0, False)
    assert m.width(1, box, (10.0, 5.0, 21.0, 12.0)) == pytest.approx((10.0, True))  # three: their median
    assert m.width(1, (0.0, 0.0, 36.0, 20.0), None) == pytest.approx((12.0, True))  # a third of this box
    assert m.width(1, box, (10.0, 5.0, 13.0, 12.0)) == pytest.approx((9.5, True))  # one gone wrong (3 px): no jump
    assert m.width(1, box, None, seen=False) == pytest.approx((9.5, True))  # held through a miss: no frame counted
    for _ in range(5):  # no outline in 6 of its last 10 frames in view (the UAV in front of trees): the box
        w = m.width(1, box, None)
    assert w == (30.0, False)
    m.keep([2])  # track 1 ended
    assert m.width(1, box, None) == (30.0, False)


@pytest.mark.parametrize("background", ["sky", "mixed"])
def test_the_range_from_the_outline_of_loose_boxes(background):
    """Boxes drawn the way the real clips' labels are (at least 26 x 21 px, 1.3 times a larger UAV,
    off centre by up to a tenth) on generated flights with their truth: read from the box the range
    is far too short; read from the UAV's outline against the sky it is close to the truth's."""
    spec = FormationSpec(
        width=640, height=480, n_frames=24, n_drones=3, range_m=(15.0, 40.0), background=background, seed=31
    )
    r = FormationRenderer(spec)
    rng = np.random.default_rng(3)
    cur = {}

    def loose(img):
        boxes = []
        for q in cur["rows"]:
            if q["x1"] is None or not q["in_frame"] or q["occluded"] > 0:
                continue
            w, h = max(1.3 * (q["x2"] - q["x1"]), 26.0), max(1.3 * (q["y2"] - q["y1"]), 21.0)
            cx, cy = q["u_px"] + rng.uniform(-0.1, 0.1) * w, q["v_px"] + rng.uniform(-0.1, 0.1) * h
            boxes.append((cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2))
        b = np.array(boxes).reshape(-1, 4)
        return Detections(b, np.full(len(b), 0.9), np.zeros(len(b), np.int64))

    err = {}
    for mode in ("box", "extent"):
        p = Neighbours(
            {"object_width_m": spec.object_width_m, "range_from": mode, "min_hits": 1},
            Context(camera=r.camera, extra={"detector": loose}),
        )
        e = []
        for i in range(spec.n_frames):
            fr, cur["rows"] = r.frame(i)
            truth = [q for q in cur["rows"] if q["x1"] is not None and q["in_frame"] and q["occluded"] <= 0]
            for t in p.step(fr).seen_tracks:
                q = min(truth, key=lambda q: np.hypot(q["u_px"] - t.u_px, q["v_px"] - t.v_px))
                e.append(t.range_m / q["range_m"] - 1)
        err[mode] = np.abs(np.array(e))
    box, extent = np.median(err["box"]), np.median(err["extent"])
    assert box > 0.25, box
    if background == "sky":
        assert extent < 0.1 and extent < 0.5 * box, (extent, box)
    else:  # below the horizon, against terrain, the outline is mostly not found: never worse
        assert extent <= 1.05 * box, (extent, box)


def test_a_near_uav_is_outlined_from_its_window_shrunk():
    """A 161 x 41 px UAV in a 240 x 120 px box (its 336 px window looked at shrunk to 96 px): the
    outline within one pixel of the shrunk window (3.5 frame px) of its extent, its width within 3 %."""
    rng = np.random.default_rng(2)
    img = np.clip(np.full((400, 500, 3), 200.0) + rng.normal(0, 2, (400, 500, 3)), 0, 255).astype(np.uint8)
    img[180:221, 170:331] = (50, 55, 60)
    e = object_extent(img, (130.0, 140.0, 370.0, 260.0))
    assert e is not None
    assert all(abs(a - b) <= 3.6 for a, b in zip(e, (169.5, 179.5, 330.5, 220.5))), e
    assert abs((e[2] - e[0]) / 161 - 1) < 0.03, e
