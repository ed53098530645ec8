"""The UAV's outline inside a loose box (``range_from = extent``): found against a plain
background, refused against texture, and the range read from it on generated scenes with truth."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from uavtune.pipelines.base import Context
from uavtune.pipelines.neighbours import Detections, Neighbours
from uavtune.pipelines.neighbours.extent import ExtentMemory, object_extent, outline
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


def test_a_faint_frame_against_the_sky_does_not_send_a_track_back_to_its_box():
    """A frame without an outline against a plain, bright background (a faint frame, an outline cut
    short) counts neither way; against texture or a dark field it counts as not found."""
    box, e = (0.0, 0.0, 30.0, 20.0), (10.0, 5.0, 20.0, 12.0)
    sky, trees = ExtentMemory(), ExtentMemory()
    for m in (sky, trees):
        for _ in range(2):
            assert m.width(1, box, e, plain=True) == (30.0, False)  # fewer than three outlines: the box
        assert m.width(1, box, e, plain=True) == pytest.approx((10.0, True))
    for _ in range(20):
        assert sky.width(1, box, None, plain=True) == pytest.approx((10.0, True))
        w = trees.width(1, box, None, plain=False)
    assert w == (30.0, False)
    # the outline itself says which: a sky window without the object is plain, texture is not
    img = sky_with_object()
    assert outline(img, (30.0, 35.0, 66.0, 65.0))[1] and outline(img, (30.0, 35.0, 66.0, 65.0))[0] is not None
    assert outline(np.full((100, 120, 3), 200, np.uint8), (30.0, 35.0, 66.0, 65.0)) == (None, True)
    rng = np.random.default_rng(1)
    texture = cv2.GaussianBlur(rng.uniform(0, 255, (100, 120, 3)).astype(np.float32), (0, 0), 1.5).astype(np.uint8)
    assert outline(texture, (30.0, 35.0, 66.0, 65.0)) == (None, False)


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


def _reference_extent(image, box, contrast=5.0):
    """The outline as the module's docstring defines it, written plainly (float arithmetic, a
    boolean ring, np.median, a loop over the parts): the reference the fast version must equal."""
    from uavtune.pipelines.neighbours import extent as E

    H, W = image.shape[:2]
    x1, y1, x2, y2 = (float(v) for v in box)
    w, h = x2 - x1, y2 - y1
    if not (w > 0 and h > 0):
        return None
    cx, cy = 0.5 * (x1 + x2), 0.5 * (y1 + y2)
    hw, hh = max(0.5 * E.GROW * w, 4.0), max(0.5 * E.GROW * h, 4.0)
    X1, Y1 = int(max(0, np.floor(cx - hw))), int(max(0, np.floor(cy - hh)))
    X2, Y2 = int(min(W, np.ceil(cx + hw))), int(min(H, np.ceil(cy + hh)))
    if X2 - X1 < 3 * E.RING_PX or Y2 - Y1 < 3 * E.RING_PX:
        return None
    p = image[Y1:Y2, X1:X2]
    k = min(1.0, E.MAX_WINDOW_PX / max(X2 - X1, Y2 - Y1))
    if k < 1.0:
        p = cv2.resize(p, (max(1, round(k * (X2 - X1))), max(1, round(k * (Y2 - Y1)))), interpolation=cv2.INTER_AREA)
    sx, sy = (X2 - X1) / p.shape[1], (Y2 - Y1) / p.shape[0]
    p = p.astype(np.float32).reshape(p.shape[0], p.shape[1], -1)
    ring = np.zeros(p.shape[:2], bool)
    ring[: E.RING_PX] = ring[-E.RING_PX :] = True
    ring[:, : E.RING_PX] = ring[:, -E.RING_PX :] = True
    bg = np.median(p[ring], axis=0)
    noise = float((1.4826 * np.median(np.abs(p[ring] - bg), axis=0)).max())
    if noise > E.MAX_BACKGROUND or float(bg.mean()) < E.MIN_BRIGHTNESS:
        return None
    diff = np.abs(p - bg).max(axis=2)
    step = max(contrast * noise, E.MIN_STEP)
    if float((diff[ring] > step).mean()) > E.RING_OUTLIERS:
        return None
    n, _, st, _ = cv2.connectedComponentsWithStats((diff > step).astype(np.uint8), connectivity=8)
    ix1, ix2 = (cx - 0.25 * w - X1) / sx, (cx + 0.25 * w - X1) / sx
    iy1, iy2 = (cy - 0.25 * h - Y1) / sy, (cy + 0.25 * h - Y1) / sy
    parts = [s for s in st[1:n] if s[0] <= ix2 and s[0] + s[2] >= ix1 and s[1] <= iy2 and s[1] + s[3] >= iy1]
    if not parts:
        return None
    a = np.array(parts)
    ex1, ey1 = X1 + a[:, 0].min() * sx - 0.5, Y1 + a[:, 1].min() * sy - 0.5
    ex2, ey2 = X1 + (a[:, 0] + a[:, 2]).max() * sx - 0.5, Y1 + (a[:, 1] + a[:, 3]).max() * sy - 0.5
    if not E.WIDTH_RANGE[0] * w <= ex2 - ex1 <= E.WIDTH_RANGE[1] * w:
        return None
    return float(ex1), float(ey1), float(ex2), float(ey2)


def test_the_outline_equals_its_plain_definition_on_random_scenes():
    """Random plain backgrounds with a blob of any colour, colour and grey, loose and offset boxes,
    any contrast: the same outline (or none) as the plain reference, to the last bit."""
    rng = np.random.default_rng(11)
    found = 0
    for _ in range(600):
        H, W = int(rng.integers(40, 260)), int(rng.integers(40, 260))
        img = np.empty((H, W, 3), np.float32)
        img[:] = rng.integers(100, 256, 3)
        img += rng.normal(0, rng.uniform(0, 8), img.shape)
        bw, bh = rng.uniform(3, W / 2), rng.uniform(3, H / 2)
        bx, by = rng.uniform(0, W - bw), rng.uniform(0, H - bh)
        centre, axes = (int(bx + bw / 2), int(by + bh / 2)), (max(1, int(bw / 2)), max(1, int(bh / 2)))
        cv2.ellipse(img, centre, axes, float(rng.uniform(0, 180)), 0, 360, rng.integers(0, 256, 3).tolist(), -1)
        img = np.clip(img, 0, 255).astype(np.uint8)
        if rng.random() < 0.3:
            img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        g = rng.uniform(1.0, 3.0)
        box = tuple(
            v + rng.normal(0, 2)
            for v in (bx - bw * (g - 1) / 2, by - bh * (g - 1) / 2, bx + bw * (g + 1) / 2, by + bh * (g + 1) / 2)
        )
        contrast = float(rng.choice([2.0, 5.0, rng.uniform(1, 10)]))
        want = _reference_extent(img, box, contrast)
        assert object_extent(img, box, contrast) == want, (box, contrast)
        found += want is not None
    assert found > 200  # the whole path was taken, not only the early refusals
