"""What the ``runway`` pipeline matches a frame against: the reference, or a key-frame.

An *anchor* is an image with its Harris corners (and ORB / SIFT features for the feature
matchers) and the homography ``H`` from reference pixels to its own pixels: the identity for the
reference itself, the accepted estimate of that frame for a key-frame. A frame is matched against
the anchor with the pre-warp ``H0 @ anchor.Hi`` (anchor pixels to frame pixels) and every match's
anchor pixel is carried back to the reference by ``anchor.Hi``, so the estimate is still the
homography from the *reference* to the frame (no chaining of H in the estimate itself: the
key-frame's own error is the only thing it inherits).

Why key-frames. Along an approach the camera flies over the ground the reference shows in its
lower half and looks at what the reference shows compressed near the horizon; a reference taken
800 m out holds the last 100 m in a band a few dozen rows high. Its corners leave the view within
the first 100-150 m (inliers fall from about 300 to under 15 while the scale at the aim point is
only 1.2x), and what remains is blown up into a blur by the pre-warp; NCC of blurred reference
patches against sharp frame patches fails. A recent frame that was well aligned holds the same
ground at nearly the frame's scale and with its texture. The pipeline re-anchors on the current
frame when the frame's scale against the anchor leaves [1 / ``key_scale``, ``key_scale``] or
its inliers fall below ``key_inliers`` (:func:`local_scale`). It does not return to the
reference by the scale alone: along an approach a frame at the reference's scale has still
left the reference's corners behind (going back to it at a scale of 1.1 lost the track on the
next frame).

The price of a chain is drift: every key-frame inherits the error of its own estimate. The
drift check (``drift_check``, :func:`reference_matches`) re-estimates a new key-frame's H with
the reference's own corners pooled in, matched *in reference coordinates*: the frame is warped
into the reference by H, after a pyramid of halvings chosen by the scale (the frame
down-sampled, not the reference blown up into a blur). These pairs carry no error of the chain,
but they thin out as the reference's view is left behind (on an 800 m approach: 110 pooled
reference inliers at 750 m, 9 at 450 m, none below 200 m), so they bound the drift in the first
half of an approach only.

Figures (``uavtune bench runway``, whole approaches: four generated approaches the defaults
were not chosen on, 960x540, 180 frames each from 584-882 m to 72-89 m before the aim point;
error of the visible runway outline in frame px, by ground distance > 600 / 300-600 / 150-300 /
< 150 m):

* reference alone (``keyframes`` off): an estimate on 35 % of the frames, none below 150 m;
* key-frames with the drift check (the default): an estimate on 100 % of the frames for ncc,
  ssd, orb and sift; ncc 0.05 / 0.22 / 1.2 / 4.8 px, median 0.32 px, 86 % within 3 px;
* without the drift check: 0.08 / 0.23 / 1.4 / 2.8 px, median 0.38 px, 89 % within 3 px (the
  check lowers the median; the share within 3 px moves within what single approaches move by);
* tracked frames matched like acquisitions (patch 11, median 3; pipeline._mode_params): ncc
  0.07 / 0.34 / 2.8 / 7.2 px, median 0.73 px, 80 % within 3 px (2026-12-24);
* re-acquisition: after five blank frames the first frame back is re-acquired on the last
  key-frame (the key-frame tests); starting over from the reference instead failed on every
  frame from 670 m to 550 m of an 800 m approach (5-8 inliers).

Ideas weighed and not taken: matching every frame in reference coordinates (the frame warped
into the reference) as the tracker itself - the reference holds too few corners of what a late
frame shows (9 matched at 450 m on an 800 m approach) and a reference pixel is several frame
pixels there; pooling the previous key-frame's matches with the current one's (median 0.83 ->
1.57 px on an approach the defaults were chosen on); more frequent key-frames (``key_inliers``
150: 0.83 -> 1.22 px there), as every hand-over adds its error.

Where a late frame's error comes from (docs/runway.md has the figures): not from the matching
against the key-frame (with every key-frame's H exact the same matching holds the runway within
0.11-0.12 px, median, to the flare) but from the chain: each hand-over passes its key-frame's
error on, and a later frame magnifies it by its scale against that key-frame (50-100x against
the reference at the bottom of a frame 100 m out). More corners, corners spread over a grid, a
second pass for a new key-frame, pooling older anchors and direct image alignment
(``cv2.findTransformECC``) were measured and none was better on every approach; the result's
``keyframe_H`` lets the benchmark split the error into the two parts.
"""

from __future__ import annotations

import cv2
import numpy as np

from . import harris, matching, preprocess
from .homography import transfer


def local_scale(H: np.ndarray, x: np.ndarray) -> float:
    """The linear scale of H at point ``x`` (its source pixel): sqrt |det J| of the Jacobian
    of the mapping there (> 1: the frame shows the neighbourhood of x larger)."""
    x = np.asarray(x, np.float64).reshape(2)
    v = H @ np.array([x[0], x[1], 1.0])
    if abs(v[2]) < 1e-12:
        return float("inf")
    y = v[:2] / v[2]
    J = (H[:2, :2] - np.outer(y, H[2, :2])) / v[2]
    return float(np.sqrt(abs(np.linalg.det(J))))


class Anchor:
    """An image the frame is matched against (see the module docstring)."""

    def __init__(
        self, gray: np.ndarray, p: dict, H: np.ndarray | None = None, index: int = -1, n_inliers: int = 0, ws=None
    ):
        self.gray = gray
        self.h, self.w = gray.shape[:2]
        self.H = np.eye(3) if H is None else np.asarray(H, np.float64)
        self.Hi = np.linalg.inv(self.H)
        self.index = index  # the frame it was taken from; -1 = the reference
        self.n_inliers = n_inliers  # the inliers of that frame's estimate
        half = int(p["patch"]) // 2
        self.pts, _ = harris.corners(
            gray,
            window=int(p["harris_window"]),
            k=float(p["harris_k"]),
            kind=p["corner_response"],
            threshold=float(p["corner_threshold"]),
            nms_radius=int(p["nms_radius"]),
            max_corners=int(p["max_corners"]),
            border=half + 1,
            ws=ws,
        )
        self.features = None
        if p["matcher"] in ("orb", "sift"):
            fn = matching.orb_features if p["matcher"] == "orb" else matching.sift_features
            self.features = fn(gray, int(p["max_corners"]) * 2)

    @property
    def is_reference(self) -> bool:
        return self.index < 0

    def to_reference(self, pts: np.ndarray) -> np.ndarray:
        """Anchor pixels -> reference pixels."""
        return pts if self.is_reference else transfer(self.Hi, pts)


class Reference(Anchor):
    """The reference image as an anchor, with what the MSE and the views need besides."""

    def __init__(self, image: np.ndarray, p: dict):
        self.image = image
        self.gray_raw = preprocess.to_gray(image)
        super().__init__(preprocess.median(self.gray_raw, int(p["median_kernel"])), p)


def reference_matches(ref: Reference, gray: np.ndarray, H: np.ndarray, p: dict, radius: float = 4.0, ws=None):
    """Matches of the reference's own corners against the frame *in reference coordinates*:
    the frame is warped into the reference by H^-1 (after halving it as often as the scale
    allows, so the warp down-samples without aliasing), the reference's corners in the part the
    frame shows are matched against the corners of the warped frame within ``radius`` reference
    pixels by NCC, and every match's warped-frame pixel is carried into the frame by H. Only the
    bounding box of that part is warped and searched (late in an approach, a band near the
    reference's horizon). Returns (reference px, frame px): pairs that carry no key-frame's error
    (the drift check)."""
    empty = (np.zeros((0, 2)), np.zeros((0, 2)))
    fh, fw = gray.shape[:2]
    # the part of the reference the frame shows: its bounding box
    rect = np.array([[0, 0], [fw - 1, 0], [fw - 1, fh - 1], [0, fh - 1]], np.float64)
    Hi = np.linalg.inv(H)
    wq = rect @ Hi[2, :2] + Hi[2, 2]
    x0, y0, x1, y1 = 0, 0, ref.w, ref.h
    if np.all(wq > 1e-9):
        q = transfer(Hi, rect)
        x0, y0 = max(0, int(np.floor(q[:, 0].min()))), max(0, int(np.floor(q[:, 1].min())))
        x1, y1 = min(ref.w, int(np.ceil(q[:, 0].max())) + 1), min(ref.h, int(np.ceil(q[:, 1].max())) + 1)
    half = int(p["patch"]) // 2
    if x1 - x0 < 4 * half + 16 or y1 - y0 < 4 * half + 16:
        return empty
    s = local_scale(H, np.array([(x0 + x1 - 1) / 2.0, (y0 + y1 - 1) / 2.0]))
    level = int(np.clip(np.floor(np.log2(max(s, 1.0))), 0, 4))
    src = gray
    for _ in range(level):
        src = cv2.pyrDown(src)
    f = 2.0**level  # frame px = f * (level px + 0.5) - 0.5
    L = np.array([[f, 0, 0.5 * f - 0.5], [0, f, 0.5 * f - 0.5], [0, 0, 1.0]])
    T = np.array([[1.0, 0, x0], [0, 1.0, y0], [0, 0, 1.0]])  # box px -> reference px
    Hl = np.linalg.inv(L) @ H @ T  # box px -> level px
    size = (x1 - x0, y1 - y0)
    warped = cv2.warpPerspective(src, Hl, size, flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)
    valid = cv2.warpPerspective(
        np.full(src.shape[:2], 255, np.uint8), Hl, size, flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP
    )
    valid = cv2.erode(valid, cv2.getStructuringElement(cv2.MORPH_RECT, (2 * half + 7, 2 * half + 7)))
    kw = dict(
        window=int(p["harris_window"]),
        k=float(p["harris_k"]),
        kind=p["corner_response"],
        threshold=float(p["corner_threshold"]),
        nms_radius=int(p["nms_radius"]),
        max_corners=int(p["max_corners"]),
        mask=valid,
        ws=ws,
    )
    wc, _ = harris.corners(warped, border=half + 4, **kw)
    # the reference's corners in that part, detected there alone (its strongest corners overall
    # lie in the near field, which the frame has left behind)
    box = ref.gray[y0:y1, x0:x1]
    pa, _ = harris.corners(box, border=half + 1, **kw)
    if len(pa) < 4 or len(wc) < 4:
        return empty
    Pa = matching.gather(box, pa, half)
    ia, ib, _ = matching.match_patches(
        pa,
        Pa,
        wc,
        matching.gather(warped, wc, half),
        radius=radius,
        min_score=float(p["min_ncc"]),
        ratio=float(p["ncc_ratio"]),
        image_area=float(size[0] * size[1]),
    )
    a, b = pa[ia].astype(np.float64), wc[ib].astype(np.float64)
    if p["subpixel"] and len(a):
        b, good = matching.refine_subpixel(Pa[ia], warped, b, half=half, search=2)
        a, b = a[good], b[good]
    return a + [x0, y0], transfer(H @ T, b)
