"""Ground speed from Canny edge regions matched across frames by histogram comparison (seeds/000 §2).

The paper's method, made to work on real flights:

1. **prefilter** grey (downscaled to ``work_width`` when the frame is wider), Gaussian blur.
2. **canny** the edge map.
3. **regions** external contours of the edge map -> bounding boxes, kept when their box area is
   within [min_area, max_area] and they do not touch the image border (a cut region's centre moves
   with the border, not with the ground); at most ``max_regions``, the strongest (most edge
   pixels) first.
4. **histogram** a grey-level histogram of each region's box in the blurred image (the box, not
   the filled contour: the contour of an edge curve is the curve itself, and the grey levels *on*
   an edge say little about the region). Regions are matched to the previous frame's with
   ``cv2.compareHist``: a pair is a candidate only inside a spatial gate around its predicted
   position; a match is the mutual best candidate with similarity >= ``hist_threshold`` (the
   paper's "95 % similarity"). Every method is turned into a similarity where 1 = identical:

   ==============  ======================================================================
   correl          the correlation coefficient itself (-1..1)
   chisqr          1 - d/4 with d = HISTCMP_CHISQR_ALT on L1-normalised histograms, i.e.
                   1 - ½Σ(a-b)²/(a+b), in 0..1 (the symmetric form: the plain HISTCMP_CHISQR
                   divides by the first histogram only, so "mutual best" would be lopsided)
   intersect       Σ min(a, b) on L1-normalised histograms, 0..1
   bhattacharyya   the Bhattacharyya coefficient Σ√(ab) = 1 - d², d = HISTCMP_BHATTACHARYYA
   hellinger       1 - d, the same OpenCV distance (OpenCV's HELLINGER *is* BHATTACHARYYA);
                   stricter than ``bhattacharyya`` at the same threshold
   ==============  ======================================================================

   The prediction for the gate is a cheap global phase correlation of the blurred frames at
   1/4 resolution (always available, also on the first pair and after a dropout), combined
   with the last estimate's rotation and scale about the principal point; when the phase
   correlation's response is too weak the last estimate's translation is used instead.
5. **motion** a coarse robust similarity fit on the matched region centres, then sub-pixel
   refinement of every coarse inlier: the previous frame's patch of the region (its box, clipped
   to 15..41 px) is found in the current frame by normalised cross-correlation within ±3 px of
   the coarse prediction, with a parabolic fit of the peak and one Lucas-Kanade (Gauss-Newton)
   polish step on the patch, which removes the parabola's "pixel locking" bias. The final fit is
   a RANSAC similarity (cv2.estimateAffinePartial2D, then least squares on the inliers) on the
   refined pairs in *undistorted, levelled* coordinates (CameraModel.normalize, rotated by the
   telemetry roll/pitch, times f_px), so that its translation is the one at the principal point
   (see common.py): yaw shows up in ``rotation_deg`` and altitude change in ``scale``, and neither
   leaks into the velocity. Without refinement (``subpixel`` off) the fit uses the region
   centroids (mean of the contour pixels), sub-pixel but noisy.

Velocity is displacement / Δt (the paper's V = Δ·t_h is dimensionally wrong). Distances in the
``regions``, ``histogram`` and ``motion`` parameters are in input-image pixels; the blur kernel
acts on the working image.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from ..base import Context, Frame, Pipeline, StageTimer, register
from ..camera import CameraModel, level_from_camera
from ..params import Param
from .common import GroundSpeedResult, quality_0_255, velocity_from_translation

HIST_METHODS = ("correl", "chisqr", "intersect", "bhattacharyya", "hellinger")
_CV_METHOD = {"correl": cv2.HISTCMP_CORREL, "chisqr": cv2.HISTCMP_CHISQR_ALT,
              "intersect": cv2.HISTCMP_INTERSECT, "bhattacharyya": cv2.HISTCMP_BHATTACHARYYA,
              "hellinger": cv2.HISTCMP_HELLINGER}

_MIN_PAIRS = 4          # fewer inlier pairs than this: no estimate
_SEARCH_R = 3           # refinement search radius around the coarse prediction (working px)
_PATCH_MIN, _PATCH_MAX = 15, 41
_PC_WIDTH = 240         # width of the images for the global phase-correlation prediction
_PC_MIN_RESPONSE = 0.03


def hist_similarity(h0: np.ndarray, h1: np.ndarray, method: str) -> float:
    """``cv2.compareHist`` turned into a similarity (1 = identical) as the module docstring says.

    ``h0``/``h1`` are L1-normalised float32 histograms."""
    d = cv2.compareHist(h0, h1, _CV_METHOD[method])
    if method in ("correl", "intersect"):
        return float(d)
    if method == "chisqr":
        return 1.0 - d / 4.0
    if method == "bhattacharyya":
        return 1.0 - d * d
    return 1.0 - d  # hellinger


@dataclass
class _State:
    t: float
    size: tuple[int, int]            # working image (w, h)
    blur: np.ndarray                 # blurred working grey image
    low: np.ndarray                  # float32 low-resolution image for the phase correlation
    boxes: np.ndarray                # (N, 4) x, y, w, h (working px)
    centres: np.ndarray              # (N, 2) box centres (working px)
    centroids: np.ndarray            # (N, 2) contour centroids (working px)
    hists: list                      # N float32 histograms
    level: np.ndarray                # 3x3 levelling rotation of this frame
    altitude: float | None


@register
class EdgesGroundSpeed(Pipeline):
    name = "groundspeed.edges"
    title = "Ground speed: Canny edge regions matched by histogram (seeds/000 §2)"
    INTERMEDIATES = ("edges",)
    PARAMS = [
        Param("blur_ksize", 5, "int", 1, 31, 2, "px", "Gaussian blur kernel size on the working image (odd; even rounds up; 1 = none)", "prefilter"),
        Param("blur_sigma", 1.2, "float", 0.0, 10.0, 0.1, "px", "Gaussian sigma (0 = derived from the kernel size)", "prefilter"),
        Param("canny_low", 40.0, "float", 0.0, 5000.0, 1.0, "", "Canny hysteresis low threshold (gradient magnitude; swapped if above high)", "canny"),
        Param("canny_high", 100.0, "float", 0.0, 5000.0, 1.0, "", "Canny hysteresis high threshold (aperture 5/7 gradients are much larger)", "canny"),
        Param("canny_aperture", "3", "enum", help="Sobel aperture of Canny", stage="canny", choices=("3", "5", "7")),
        Param("canny_l2", False, "bool", help="use the L2 gradient norm instead of L1", stage="canny"),
        Param("min_area", 64.0, "float", 1.0, 1e7, 1.0, "px²", "smallest region bounding-box area (input pixels)", "regions"),
        Param("max_area", 40000.0, "float", 1.0, 1e7, 100.0, "px²", "largest region bounding-box area (input pixels)", "regions"),
        Param("max_regions", 120, "int", 4, 5000, 1, "", "region cap: keep the strongest (most edge pixels)", "regions"),
        Param("hist_bins", 32, "int", 2, 256, 1, "", "grey-level histogram bins per region", "histogram"),
        Param("hist_method", "correl", "enum", help="cv2.compareHist method, converted to a similarity (1 = identical)", stage="histogram", choices=HIST_METHODS),
        Param("hist_threshold", 0.95, "float", -1.0, 1.0, 0.01, "", "least similarity for a match (paper: 95 %)", "histogram", resets=False),
        Param("gate_px", 24.0, "float", 1.0, 500.0, 1.0, "px", "search gate radius around the predicted position of a region (input pixels)", "motion", resets=False),
        Param("fit_tol_px", 1.0, "float", 0.05, 50.0, 0.05, "px", "RANSAC inlier tolerance of the similarity fit (input pixels)", "motion", resets=False),
        Param("subpixel", True, "bool", help="refine each match by patch correlation (else: contour centroids)", stage="motion", resets=False),
        Param("work_width", 960, "int", 160, 8192, 16, "px", "frames wider than this are downscaled first (speed)", "motion"),
    ]

    def __init__(self, params: dict[str, Any] | None = None, context: Context | None = None):
        self.want: set[str] = set()
        super().__init__(params, context)

    def reset(self) -> None:
        self._prev: _State | None = None
        self._last: np.ndarray | None = None     # last fitted 2x3 similarity (working ideal px)

    # ---------------------------------------------------------------------------------------
    def step(self, frame: Frame) -> GroundSpeedResult:
        p = self.params
        timer = StageTimer()
        res = GroundSpeedResult(frame=frame.index, t_s=float(frame.t))
        img = frame.image
        H, W = img.shape[:2]

        # -- prefilter ------------------------------------------------------------------------
        grey = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY) if img.ndim == 3 else img
        if grey.dtype != np.uint8:
            grey = np.clip(grey, 0, 255).astype(np.uint8)
        scale = min(1.0, p["work_width"] / W)
        if scale < 1.0:
            ww, wh = max(1, int(round(W * scale))), max(1, int(round(H * scale)))
            grey = cv2.resize(grey, (ww, wh), interpolation=cv2.INTER_AREA)
        else:
            ww, wh = W, H
        sx, sy = ww / W, wh / H
        k = int(p["blur_ksize"]) | 1
        blur = cv2.GaussianBlur(grey, (k, k), p["blur_sigma"]) if k > 1 else grey
        timer.lap("prefilter")

        # -- canny ----------------------------------------------------------------------------
        edges = cv2.Canny(blur, p["canny_low"], p["canny_high"], apertureSize=int(p["canny_aperture"]),
                          L2gradient=p["canny_l2"])
        if "edges" in self.want:
            res.intermediates["edges"] = edges if (ww, wh) == (W, H) else \
                cv2.resize(edges, (W, H), interpolation=cv2.INTER_NEAREST)
        timer.lap("canny")

        # -- regions --------------------------------------------------------------------------
        boxes, centroids = self._regions(edges, sx * sy)
        centres = boxes[:, :2] + (boxes[:, 2:] - 1) * 0.5
        res.regions = np.column_stack((boxes[:, 0] / sx, boxes[:, 1] / sy,
                                       boxes[:, 2] / sx, boxes[:, 3] / sy)).astype(np.float32) \
            if len(boxes) else np.zeros((0, 4), np.float32)
        timer.lap("regions")

        # -- histogram ------------------------------------------------------------------------
        bins = int(p["hist_bins"])
        hists = []
        for x, y, w, h in boxes.astype(int):
            hh = cv2.calcHist([blur[y:y + h, x:x + w]], [0], None, [bins], [0, 256])
            hists.append(hh / max(1.0, float(w * h)))
        tel = frame.telemetry
        roll = (tel.roll_deg if tel is not None and tel.roll_deg is not None else 0.0)
        pitch = (tel.pitch_deg if tel is not None and tel.pitch_deg is not None else 0.0)
        low = cv2.resize(blur, (_PC_WIDTH, max(8, int(round(wh * _PC_WIDTH / ww)))),
                         interpolation=cv2.INTER_AREA).astype(np.float32) if ww > _PC_WIDTH \
            else blur.astype(np.float32)
        cur = _State(t=float(frame.t), size=(ww, wh), blur=blur, low=low, boxes=boxes, centres=centres,
                     centroids=centroids, hists=hists, level=level_from_camera(roll, pitch),
                     altitude=self.context.altitude_for(frame))
        prev = self._prev
        self._prev = cur
        if prev is None or prev.size != cur.size:
            if prev is not None:
                self._last = None
            timer.lap("histogram")
            res.note = "first frame: no previous frame to compare with"
            res.timings_ms = timer.ms
            return res

        cam = self.context.camera.for_size(W, H) if self.context.camera is not None \
            else CameraModel.default_for(W, H)
        camw = cam.for_size(ww, wh)
        pred = self._predict(prev, cur, camw)
        pairs, sims = self._match(prev, cur, pred, p["gate_px"] * 0.5 * (sx + sy))
        timer.lap("histogram")

        # -- motion ---------------------------------------------------------------------------
        self._motion(prev, cur, pairs, camw, res, sx, sy, cam)
        timer.lap("motion")
        res.timings_ms = timer.ms
        return res

    # ---------------------------------------------------------------------------------------
    def _regions(self, edges: np.ndarray, area_scale: float) -> tuple[np.ndarray, np.ndarray]:
        p = self.params
        contours, _ = cv2.findContours(edges, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        if not contours:
            return np.zeros((0, 4), np.float64), np.zeros((0, 2))
        wh = edges.shape
        rects = np.array([cv2.boundingRect(c) for c in contours], np.float64).reshape(-1, 4)
        lengths = np.array([len(c) for c in contours])
        area = rects[:, 2] * rects[:, 3]
        ok = (area >= p["min_area"] * area_scale) & (area <= p["max_area"] * area_scale)
        ok &= (rects[:, 0] > 0) & (rects[:, 1] > 0) & (rects[:, 0] + rects[:, 2] < wh[1]) \
            & (rects[:, 1] + rects[:, 3] < wh[0])
        idx = np.flatnonzero(ok)
        idx = idx[np.argsort(-lengths[idx], kind="stable")][: int(p["max_regions"])]
        cents = np.array([contours[i].reshape(-1, 2).mean(axis=0) for i in idx]).reshape(-1, 2)
        return rects[idx], cents

    def _predict(self, prev: _State, cur: _State, camw: CameraModel) -> np.ndarray:
        """Predicted current positions (working px) of the previous regions' centres."""
        (dx, dy), resp = cv2.phaseCorrelate(prev.low, cur.low)
        f = cur.size[0] / cur.low.shape[1]
        t = np.array([dx * f, dy * f])
        A = np.eye(2)
        if self._last is not None:
            A = self._last[:, :2]
            if resp < _PC_MIN_RESPONSE:
                t = self._last[:, 2]
        c = np.array([camw.cx, camw.cy])
        return (prev.centres - c) @ A.T + c + t

    def _match(self, prev: _State, cur: _State, pred: np.ndarray, gate: float) -> tuple[np.ndarray, np.ndarray]:
        n0, n1 = len(prev.boxes), len(cur.boxes)
        if n0 == 0 or n1 == 0:
            return np.zeros((0, 2), int), np.zeros(0)
        d2 = ((pred[:, None, :] - cur.centres[None, :, :]) ** 2).sum(-1)
        cand = np.argwhere(d2 <= gate * gate)
        S = np.full((n0, n1), -np.inf)
        method = self.params["hist_method"]
        for i, j in cand:
            S[i, j] = hist_similarity(prev.hists[i], cur.hists[j], method)
        best_j = S.argmax(axis=1)
        best_i = S.argmax(axis=0)
        i = np.arange(n0)
        mutual = (best_i[best_j] == i) & (S[i, best_j] >= self.params["hist_threshold"])
        pairs = np.column_stack((i[mutual], best_j[mutual]))
        return pairs, S[pairs[:, 0], pairs[:, 1]]

    # ---------------------------------------------------------------------------------------
    def _motion(self, prev: _State, cur: _State, pairs: np.ndarray, camw: CameraModel,
                res: GroundSpeedResult, sx: float, sy: float, cam: CameraModel) -> None:
        p = self.params
        total = min(len(prev.boxes), len(cur.boxes))
        fw = camw.f_px
        tol = p["fit_tol_px"] * 0.5 * (sx + sy)
        dt = cur.t - prev.t
        if len(pairs) < _MIN_PAIRS:
            res.note = f"too few matched regions ({len(pairs)} of {total})"
            res.quality = quality_0_255(0, total)
            return
        if p["subpixel"]:
            # coarse fit on box centres, then refine the coarse inliers
            a0 = prev.centres[pairs[:, 0]]
            a1 = cur.centres[pairs[:, 1]]
            u0 = _ideal(a0, camw, prev.level)
            u1 = _ideal(a1, camw, cur.level)
            M, inl = _fit(u0, u1, max(3.0, 2.0 * tol))
            if M is None:
                res.note = f"no consistent motion among {len(pairs)} matched regions"
                return
            keep = np.flatnonzero(inl)
            q0, q1, ok = self._refine(prev, cur, prev.boxes[pairs[keep, 0]], M, camw)
            pts0 = a0.copy(); pts1 = a1.copy()
            valid = np.zeros(len(pairs), bool)
            pts0[keep[ok]] = q0[ok]
            pts1[keep[ok]] = q1[ok]
            valid[keep[ok]] = True
        else:
            pts0 = prev.centroids[pairs[:, 0]]
            pts1 = cur.centroids[pairs[:, 1]]
            valid = np.ones(len(pairs), bool)
        res.matches = np.column_stack(((pts0[:, 0] + 0.5) / sx - 0.5, (pts0[:, 1] + 0.5) / sy - 0.5,
                                       (pts1[:, 0] + 0.5) / sx - 0.5, (pts1[:, 1] + 0.5) / sy - 0.5)).astype(np.float32)
        res.prev_points = res.matches[:, :2].copy()
        res.points = res.matches[:, 2:].copy()
        res.inliers = np.zeros(len(pairs), bool)
        vi = np.flatnonzero(valid)
        if len(vi) < _MIN_PAIRS:
            res.note = f"too few refined matches ({len(vi)} of {len(pairs)})"
            return
        u0 = _ideal(pts0[vi], camw, prev.level)
        u1 = _ideal(pts1[vi], camw, cur.level)
        M, inl = _fit(u0, u1, tol)
        if M is None or inl.sum() < _MIN_PAIRS:
            res.note = f"no consistent motion among {len(vi)} matched regions"
            return
        res.inliers[vi[inl]] = True
        n_in = int(inl.sum())
        res.n_points = n_in
        res.quality = quality_0_255(n_in, total)
        self._last = M
        t = M[:, 2]
        rot = math.degrees(math.atan2(M[1, 0], M[0, 0]))
        s = math.hypot(M[0, 0], M[1, 0])
        res.flow_px = (float(t[0] * cam.f_px / fw), float(t[1] * cam.f_px / fw))
        res.rotation_deg = rot
        res.scale = s
        if dt <= 0:
            res.note = f"time does not advance between frames (dt = {dt:g} s)"
            return
        res.dt_s = dt
        res.yaw_rate_dps = -rot / dt
        h = cur.altitude
        if h is None or not (h > 0):
            res.note = "no altitude: give one (--altitude) or telemetry"
            return
        res.altitude_m = float(h)
        res.climb_mps = float(h * (1.0 - s) / dt)
        res.vx_mps, res.vy_mps = velocity_from_translation(t, fw, h, dt)

    def _refine(self, prev: _State, cur: _State, boxes: np.ndarray, M: np.ndarray,
                camw: CameraModel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Template-match each previous region's patch in the current frame near the coarse model."""
        n = len(boxes)
        q0 = np.zeros((n, 2)); q1 = np.zeros((n, 2)); ok = np.zeros(n, bool)
        if n == 0:
            return q0, q1, ok
        W, H = cur.size
        cxy = boxes[:, :2] + (boxes[:, 2:] - 1) * 0.5
        half = np.clip(np.floor(boxes[:, 2:] / 2), (_PATCH_MIN - 1) // 2, (_PATCH_MAX - 1) // 2).astype(int)
        ic = np.round(cxy).astype(int)
        # predicted positions of the patch centres through the coarse model (distorted working px)
        pr = _from_ideal(_ideal(ic.astype(np.float64), camw, prev.level) @ M[:, :2].T + M[:, 2], camw, cur.level)
        r = _SEARCH_R
        A, B = prev.blur, cur.blur
        for k in range(n):
            hx, hy = half[k]
            x0, y0 = ic[k]
            if x0 - hx < 0 or y0 - hy < 0 or x0 + hx >= W or y0 + hy >= H:
                continue
            px, py = int(round(pr[k, 0])), int(round(pr[k, 1]))
            if px - hx - r - 1 < 0 or py - hy - r - 1 < 0 or px + hx + r + 1 >= W or py + hy + r + 1 >= H:
                continue
            tpl = A[y0 - hy:y0 + hy + 1, x0 - hx:x0 + hx + 1]
            win = B[py - hy - r:py + hy + r + 1, px - hx - r:px + hx + r + 1]
            cc = cv2.matchTemplate(win, tpl, cv2.TM_CCOEFF_NORMED)
            _, mx, _, (bx, by) = cv2.minMaxLoc(cc)
            if not (0 < bx < 2 * r and 0 < by < 2 * r) or mx < 0.5:
                continue
            ox = _parabola(cc[by, bx - 1], cc[by, bx], cc[by, bx + 1])
            oy = _parabola(cc[by - 1, bx], cc[by, bx], cc[by + 1, bx])
            q0[k] = (x0, y0)
            q1[k] = (px - r + bx + ox, py - r + by + oy)
            ok[k] = True
        return q0, q1, ok


def _parabola(a: float, b: float, c: float) -> float:
    den = a - 2.0 * b + c
    if den >= 0:
        return 0.0
    return float(np.clip(0.5 * (a - c) / den, -0.5, 0.5))


def _ideal(pts: np.ndarray, cam: CameraModel, level: np.ndarray) -> np.ndarray:
    """Distorted pixels -> undistorted, levelled coordinates times f_px (origin at the principal point)."""
    n = cam.normalize(pts)
    if not np.allclose(level, np.eye(3)):
        r = np.column_stack((n, np.ones(len(n)))) @ level.T
        n = r[:, :2] / r[:, 2:3]
    return n * cam.f_px


def _from_ideal(u: np.ndarray, cam: CameraModel, level: np.ndarray) -> np.ndarray:
    n = np.asarray(u, np.float64) / cam.f_px
    if not np.allclose(level, np.eye(3)):
        r = np.column_stack((n, np.ones(len(n)))) @ level  # level.T^-1 = level
        n = r[:, :2] / r[:, 2:3]
    return cam.project_normalized(n)


def _fit(u0: np.ndarray, u1: np.ndarray, tol: float) -> tuple[np.ndarray | None, np.ndarray]:
    """Robust similarity u1 = s R u0 + t: RANSAC, then least squares on the inliers (twice)."""
    inl = np.zeros(len(u0), bool)
    if len(u0) < 2:
        return None, inl
    M, mask = cv2.estimateAffinePartial2D(u0.astype(np.float64), u1.astype(np.float64), method=cv2.RANSAC,
                                          ransacReprojThreshold=tol, maxIters=500, confidence=0.995,
                                          refineIters=0)
    if M is None or mask is None:
        return None, inl
    inl = mask.ravel().astype(bool)
    for _ in range(2):
        if inl.sum() < 2:
            return None, inl
        M = _lsq_similarity(u0[inl], u1[inl])
        err = np.linalg.norm(u0 @ M[:, :2].T + M[:, 2] - u1, axis=1)
        inl = err <= tol
    if inl.sum() < 2:
        return None, inl
    return M, inl


def _lsq_similarity(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Least-squares similarity b = [[p, -q], [q, p]] a + t."""
    ma, mb = a.mean(0), b.mean(0)
    a0, b0 = a - ma, b - mb
    den = (a0 ** 2).sum()
    if den <= 0:
        pp, qq = 1.0, 0.0
    else:
        pp = (a0 * b0).sum() / den
        qq = (a0[:, 0] * b0[:, 1] - a0[:, 1] * b0[:, 0]).sum() / den
    R = np.array([[pp, -qq], [qq, pp]])
    t = mb - R @ ma
    return np.column_stack((R, t))
