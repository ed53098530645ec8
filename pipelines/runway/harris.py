"""Harris corners of seeds/001 §III.A.

(a) window W (``window``, 5 x 5 in the paper) and threshold T; (b) Sobel gradients; (c) the
2 x 2 structure matrix G summed over W; (d) the *smallest-eigenvalue* variant: a pixel is a
candidate when lambda_min(G) > T (Shi-Tomasi), or the classic Harris response
det(G) - k trace(G)^2 (``response="harris"``); (e) uniqueness: a candidate survives only when
it is the largest response in its (2r+1) x (2r+1) neighbourhood (non-maximum suppression,
radius r = ``nms_radius``). A cap keeps the ``max_corners`` strongest.

Decision: the paper's T is an absolute number, which depends on the image contrast and on the
gradient operator's scale; here T is *relative* to the strongest response of the image
(``threshold`` in [0, 1], as OpenCV's goodFeaturesToTrack quality level), so one value works
for dark and bright frames alike. Corners closer than ``border`` pixels to the image edge are
dropped (their NCC patches would be truncated).
"""
from __future__ import annotations

import cv2
import numpy as np


def response(gray: np.ndarray, *, window: int = 5, k: float = 0.04, kind: str = "min_eig") -> np.ndarray:
    """The corner response (float32, same size): lambda_min(G) or det(G) - k tr(G)^2."""
    if kind == "harris":
        return cv2.cornerHarris(gray, int(window), 3, float(k))
    return cv2.cornerMinEigenVal(gray, int(window), 3)


def corners(gray: np.ndarray, *, window: int = 5, k: float = 0.04, kind: str = "min_eig",
            threshold: float = 0.01, nms_radius: int = 4, max_corners: int = 500,
            border: int = 8, mask: np.ndarray | None = None,
            resp: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Corner positions (N, 2) float32 (x, y integer pixel centres) and their responses (N,),
    strongest first."""
    R = response(gray, window=window, k=k, kind=kind) if resp is None else resp
    h, w = R.shape
    r = max(1, int(nms_radius))
    dil = cv2.dilate(R, cv2.getStructuringElement(cv2.MORPH_RECT, (2 * r + 1, 2 * r + 1)))
    rmax = float(R.max()) if R.size else 0.0
    if rmax <= 0:
        return np.zeros((0, 2), np.float32), np.zeros(0, np.float32)
    cand = (R >= dil) & (R > float(threshold) * rmax)
    b = int(border)
    if b > 0:
        cand[:b, :] = False
        cand[-b:, :] = False
        cand[:, :b] = False
        cand[:, -b:] = False
    if mask is not None:
        cand &= mask > 0
    ys, xs = np.nonzero(cand)
    vals = R[ys, xs]
    if len(vals) > max_corners:
        top = np.argpartition(-vals, max_corners - 1)[:max_corners]
        ys, xs, vals = ys[top], xs[top], vals[top]
    order = np.argsort(-vals, kind="stable")
    pts = np.column_stack((xs[order], ys[order])).astype(np.float32)
    return pts, vals[order].astype(np.float32)
