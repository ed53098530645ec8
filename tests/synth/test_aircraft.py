"""The generated aircraft of uavtune.synth.aircraft (aeroplanes and helicopters: negatives for the
patch verifier; quadcopters: positives): the box returned is where the aircraft was drawn, at the
sizes promised, the same for the same seed."""

from __future__ import annotations

import numpy as np
import pytest

from uavtune.synth.aircraft import aeroplane, helicopter, paste_aircraft, quadcopter, random_view, render_aircraft


@pytest.mark.parametrize("kind", ["aeroplane", "helicopter", "quadcopter"])
def test_a_pasted_aircraft_lies_in_its_box_at_the_promised_size(kind):
    rng = np.random.default_rng(5)
    sides = []
    for _ in range(40):
        bg = np.full((512, 640, 3), 170, np.uint8)
        img = bg.copy()
        box = paste_aircraft(img, rng, kind)
        # more than a faint rotor disc changes (the box bounds what is drawn at alpha > 0.1)
        changed = np.abs(img.astype(int) - bg).max(axis=2) > 40
        ys, xs = np.nonzero(changed)
        assert len(xs), "nothing was drawn"
        x1, y1, x2, y2 = box
        # every clearly changed pixel is inside the box (2 px of blur allowed)
        assert xs.min() >= x1 - 2 and xs.max() < x2 + 2 and ys.min() >= y1 - 2 and ys.max() < y2 + 2
        sides.append(max(x2 - x1, y2 - y1))
    assert 4 <= min(sides) and max(sides) <= 126  # 6-120 px before the blur and the alpha cut
    assert np.median(sides) > 12  # log-uniform: not all tiny


def test_the_same_seed_draws_the_same_aircraft():
    a, b = (np.full((256, 320, 3), 120, np.uint8) for _ in range(2))
    paste_aircraft(a, np.random.default_rng(9))
    paste_aircraft(b, np.random.default_rng(9))
    assert np.array_equal(a, b)


def test_render_is_orthographic_at_the_asked_scale():
    """An aeroplane of length 1 seen exactly side-on (camera looking along its left wing) spans
    its length in pixels: ``length_px`` (+ the 2-px margin each side)."""
    parts = aeroplane(np.random.default_rng(0))
    # camera x right = body -X (nose left), y down = -Z, z ahead = -Y... a side view
    R = np.array([[-1.0, 0, 0], [0, 0, -1.0], [0, -1.0, 0]])
    pre, a = render_aircraft(parts, R, 50.0)
    cols = np.nonzero(a.max(axis=0) > 0.5)[0]
    assert abs((cols.max() - cols.min() + 1) - 50) <= 2
    assert helicopter(np.random.default_rng(0)) and random_view(np.random.default_rng(0)).shape == (3, 3)


def test_a_quadcopter_seen_from_below_is_compact_and_an_aeroplane_is_not():
    """Straight from below (the camera looking up along the body's -Z): a quadcopter's drawn
    extent is about as wide as long (four arms), an aeroplane's is its wing span against a slim
    fuselage: most of its bounding box is sky."""
    up = np.array([[0.0, -1, 0], [-1.0, 0, 0], [0, 0, -1.0]])  # x right = -Y, y down = -X, z ahead = -Z
    fill = {}
    for kind, make in (("quadcopter", quadcopter), ("aeroplane", aeroplane)):
        vals = []
        for seed in range(8):
            _, a = render_aircraft(make(np.random.default_rng(seed)), up, 60.0)
            m = a > 0.5
            ys, xs = np.nonzero(m)
            w, h = np.ptp(xs) + 1, np.ptp(ys) + 1
            vals.append((min(w, h) / max(w, h), m.sum() / (w * h)))
        fill[kind] = np.median(np.array(vals), axis=0)
    assert fill["quadcopter"][0] > 0.8  # square
    assert fill["aeroplane"][1] < fill["quadcopter"][1]  # more sky in an aeroplane's box


def test_an_unknown_kind_is_refused_by_name():
    with pytest.raises(ValueError, match="kind 'glider': expected one of aeroplane, helicopter, quadcopter"):
        paste_aircraft(np.zeros((64, 64, 3), np.uint8), np.random.default_rng(0), "glider")
