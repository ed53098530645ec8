"""The patch verifier of pipelines/neighbours/verifier.py: where its patches come from, and the
shipped verifier on real clips it never saw (skipping, naming the file, without the public data)."""

from __future__ import annotations

import numpy as np
import pytest

from uavtune.pipelines.base import InputError
from uavtune.pipelines.neighbours.verifier import Verifier, crop_patches, patch_sides, scale_patches


def coordinate_image(w=240, h=180):
    """Channel 0 holds each pixel's x, channel 1 its y (pixel-centre convention)."""
    y, x = np.mgrid[0:h, 0:w].astype(np.float32)
    return np.dstack([x, y, np.zeros_like(x)])


@pytest.mark.parametrize(
    "box, patch",
    [
        ((95.0, 75.0, 105.0, 85.0), 11),  # 11 px box, x2 context = 22 px: shrunk by 2
        ((120.3, 60.7, 140.3, 70.7), 16),  # off the pixel grid, wider than high
        ((50.0, 40.0, 53.0, 42.0), 32),  # tiny: the 16-px floor, enlarged
    ],
)
def test_a_patch_is_centred_on_the_box_at_context_times_its_side(box, patch):
    img = coordinate_image()
    b = np.array([box])
    side = patch_sides(b, 2.0, 16.0)[0]
    assert side == pytest.approx(max(2.0 * (max(box[2] - box[0], box[3] - box[1]) + 1), 16.0))
    p = crop_patches(img, b, patch, 2.0, 16.0)[0]
    assert p.shape == (3, patch, patch)
    cx, cy = (box[0] + box[2]) / 2, (box[1] + box[3]) / 2
    n = round(side)
    # the n x n pixels around the centre, sampled bilinearly: their mean is the centre
    assert p[0].mean() == pytest.approx(cx, abs=1e-3) and p[1].mean() == pytest.approx(cy, abs=1e-3)
    if n % patch == 0:  # an area average of n / patch whole pixels per patch pixel spans n (1 - 1 / patch)
        assert p[0, 0, -1] - p[0, 0, 0] == pytest.approx(n * (1 - 1 / patch), abs=1e-3)


def test_the_scales_of_a_patch_keep_their_ratio_down_to_the_floor():
    """Several contexts: three channels each, all centred on the box, the k-th spanning
    contexts[k] / contexts[0] times the first, for a tiny box on the floor too."""
    img = coordinate_image(400, 300)
    for box in ((180.0, 140.0, 200.0, 150.0), (200.0, 150.0, 202.0, 151.0)):  # 21 px, and 3 px (the floor)
        p = scale_patches(img, np.array([box]), 32, (1.25, 3.0), 16.0)[0]
        assert p.shape == (6, 32, 32)
        cx = (box[0] + box[2]) / 2
        assert p[0].mean() == pytest.approx(cx, abs=1e-2) and p[3].mean() == pytest.approx(cx, abs=1e-2)
        span1, span2 = p[0, 0, -1] - p[0, 0, 0], p[3, 0, -1] - p[3, 0, 0]
        assert span2 / span1 == pytest.approx(3.0 / 1.25, rel=0.05)
        assert np.array_equal(p[:3], crop_patches(img, np.array([box]), 32, 1.25, 16.0)[0])


def test_a_patch_at_the_image_edge_repeats_the_border():
    img = coordinate_image()
    p = crop_patches(img, np.array([[0.0, 0.0, 9.0, 9.0]]), 20, 2.0, 16.0)[0]  # a 20-px patch around (4.5, 4.5)
    assert p[0].min() == 0.0 and p[1].min() == 0.0  # left / top columns repeat pixel 0, nothing is black beyond
    assert p[0, 0, -1] == pytest.approx(14.0, abs=1e-3)  # the right side: 4.5 + 10 - 0.5


def test_a_file_that_is_not_a_verifier_is_refused_in_one_line(tmp_path):
    bad = tmp_path / "v.onnx"
    bad.write_bytes(b"not an onnx file")
    with pytest.raises(InputError) as e:
        Verifier(bad)
    assert str(bad) in str(e.value) and "\n" not in str(e.value)
