"""``groundspeed.edges``: ground speed from Canny edge regions matched across frames by their
grey-level histograms (§2 of Kochan, Ważny and Falkowski, "The concept of determining ground speed
with limited access to GNSS signal on UAV"), made to work on real flights.

Per frame:

1. **prefilter** grey, downscaled (INTER_AREA) to ``work_width`` when wider (the camera is
   scaled with it, so metres stay right), Gaussian blur.
2. **canny** the edge map (``cv2.Canny``). With ``canny_adaptive`` (the default) both thresholds
   are multiplied by the frame's contrast gain (``contrast_gain``: the 90th percentile of the
   L1 Sobel gradient magnitude over 90, its value on the generated terrain the defaults were set
   on, clamped to 1/16..4), so ``canny_low`` / ``canny_high`` are the thresholds for a frame of
   that contrast and the edge map keeps its density over smooth fields, haze or bright sand.
   Fixed thresholds fail there: flights over aerial images with generated motion (960x540,
   1.5 grey levels of noise, 45 frames each, straight and yawing with blur) were estimated on
   20 / 17 of 44 frames over a smooth NAIP field (gradient p90 24) and 14 / 39 over a DJI survey
   photo of lawn (p90 164), against 44 / 44 and 38 / 44 with the gain; on the generated
   flights of the benchmark the median speed error stays 0.06 % (0.055 % fixed, 0.059 % with
   the gain; p95 0.22 % and 0.18 %), 2026-12-24. Off, the thresholds are absolute, as in the
   paper. Parallel crop rows and a nearly flat frame (contrast of a few grey levels) give no
   estimate either way: their edges are long lines or noise, and no region is found again.
3. **regions** external contours of the edge map (``cv2.findContours``, RETR_EXTERNAL) ->
   bounding boxes. A region is kept when its box area is within [min_area, max_area] and the box
   does not touch the image border (a region cut by the border moves with the border, not with
   the ground); at most ``max_regions``, the strongest first (strength = contour length, i.e.
   how many edge pixels the region has).
4. **histogram** a grey-level histogram of each region's *box* in the blurred image (the box,
   not the filled contour: the contour of an edge curve is the curve itself, and the grey levels
   on an edge say little about the region). Regions are matched to the previous frame's with
   ``cv2.compareHist``: a pair is a candidate only when the current region's centre lies within
   ``gate_px`` of the previous region's *predicted* position, so identical-looking regions far
   away never match; a match is the mutual best candidate with similarity >= ``hist_threshold``
   (the paper's "95 % similarity"). Every method is converted into a similarity where 1 means
   identical, on L1-normalised histograms:

   ==============  ======================================================================
   correl          the correlation coefficient itself (-1..1)
   chisqr          1 - d/4, d = HISTCMP_CHISQR_ALT, i.e. 1 - ½Σ(a-b)²/(a+b), 0..1 (the
                   symmetric chi-square: the plain HISTCMP_CHISQR divides by the first
                   histogram only, which makes "mutual best" lopsided)
   intersect       Σ min(a, b), 0..1
   bhattacharyya   the Bhattacharyya coefficient Σ√(ab) = 1 - d², d = HISTCMP_BHATTACHARYYA
   hellinger       1 - d with the same OpenCV distance (OpenCV's HELLINGER *is*
                   BHATTACHARYYA), so it is the stricter of the two at one threshold
   ==============  ======================================================================

   Prediction (``predict``): ``previous`` uses the last estimate (rotation, scale and
   translation of the previous frame pair) and falls back to a global phase correlation of the
   two blurred frames at 1/4 resolution (translation only) when there is no last estimate or
   the gated match finds no consistent motion; ``phasecorr`` always uses the phase correlation
   (composed with the last rotation and scale when there are some); ``none`` assumes no motion.
   Predictions are applied in undistorted, levelled coordinates (as the fit below), so barrel
   distortion does not shift the gate towards the image corners.
5. **motion** a coarse robust similarity fit on the matched box centres (tolerance
   max(3 px, 2 x ``fit_tol_px``): box centres jitter by a pixel or so when an edge chain grows or
   shrinks), then **sub-pixel refinement** of every coarse inlier (``subpixel``): the previous
   frame's 21 x 21 px patch at the region's centre is aligned in the current frame by iterative
   gradient-based template matching (translation-only Lucas-Kanade at a single level,
   ``cv2.calcOpticalFlowPyrLK``: one C call for all patches) started at the coarse model's
   prediction, which is well within a pixel of the answer. Integer NCC template matching with a
   parabolic peak fit is not used: it is biased towards whole pixels by up to 0.06 px (1.7 % at
   3.4 px/frame) and costs ~20 µs a region (per-patch phase correlation costs more still).
   Patches that move more than 1.5 px from the prediction, or lack texture, are dropped. Without
   refinement the fit uses the regions' centroids (mean of the contour pixels): sub-pixel, but
   noisy (1-6 % speed error on the synthetic flights).

   The final fit is a RANSAC similarity (``cv2.estimateAffinePartial2D``, tolerance
   ``fit_tol_px``, then least squares on the inliers) in *undistorted, levelled* pixels about
   the principal point (CameraModel.normalize, rays rotated by the telemetry roll/pitch with
   ``level_from_camera`` and re-projected, times f_px). Between two frames of a nadir camera
   the ground moves as a similarity about the principal point (see common.py), so the fitted
   translation *is* the one at the principal point: yaw goes into ``rotation_deg``, altitude
   change into ``scale``, and neither leaks into the velocity. One correction follows: a
   translation-only patch alignment under rotation/zoom measures the motion of the patch's
   gradient-weighted centre, not of its centre (0.1 px for 2 % zoom); that term is linear in
   the fitted rotation/zoom, so it is subtracted per patch and the similarity refitted
   (see ``refine`` in edges_motion.py).

Metres from the altitude (telemetry, else the context's fixed altitude) and the focal length;
velocity = displacement / Δt with Δt from the frame times (§2.2 of the paper writes V = Δ·t_h,
which is dimensionally wrong). ``quality`` (0..255, PX4Flow style) is the share of regions that
were matched *and* are inliers of the final fit, out of the regions that could have been
matched (the smaller of the two frames' region counts).

Pixel parameters (areas, gate, tolerance) are in input-image pixels and scaled to the working
image internally; the blur kernel acts on the working image. ``matches`` are previous region
centre -> where refinement found it in the current frame (the matched regions' centroids when
``subpixel`` is off, or for pairs that refinement dropped), in input pixels; ``inliers`` marks
the pairs of the final fit; ``points``/``prev_points`` carry the same ends.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from ..base import Context, Frame, Pipeline, StageTimer, register
from ..camera import CameraModel, level_from_camera
from ..params import Bool, Enum, Float, Int, stage
from .common import GroundSpeedResult, quality_0_255, velocity_from_translation
from .edges_motion import fit as _fit
from .edges_motion import from_ideal as _from_ideal
from .edges_motion import ideal as _ideal
from .edges_motion import refine as _refine
from .edges_motion import refit as _refit

HIST_METHODS = ("correl", "chisqr", "intersect", "bhattacharyya", "hellinger")
_CV_METHOD = {
    "correl": cv2.HISTCMP_CORREL,
    "chisqr": cv2.HISTCMP_CHISQR_ALT,
    "intersect": cv2.HISTCMP_INTERSECT,
    "bhattacharyya": cv2.HISTCMP_BHATTACHARYYA,
    "hellinger": cv2.HISTCMP_HELLINGER,
}

_COARSE_TOL_PX = 3.0  # least tolerance of the coarse fit on box centres (working px)
_PC_WIDTH = 240  # width of the images for the phase-correlation prediction
_PC_MIN_RESPONSE = 0.02


def _similarity(d, method: str):
    """A ``cv2.compareHist`` result (scalar or array) -> similarity, as the module docstring says."""
    if method == "chisqr":
        return 1.0 - d / 4.0
    if method == "bhattacharyya":
        return 1.0 - d * d
    if method == "hellinger":
        return 1.0 - d
    return d  # correl, intersect


def hist_similarity(h0: np.ndarray, h1: np.ndarray, method: str) -> float:
    """``cv2.compareHist`` of two L1-normalised float32 histograms as a similarity (1 = identical)."""
    return float(_similarity(cv2.compareHist(h0, h1, _CV_METHOD[method]), method))


CONTRAST_REF = 90.0  # contrast_gain's gradient percentile on the generated terrain the Canny defaults were set on
CONTRAST_GAIN_RANGE = (1.0 / 16.0, 4.0)


def contrast_gain(grey: np.ndarray) -> float:
    """How much stronger than typical this frame's gradients are: the 90th percentile of the
    L1 Sobel gradient magnitude (the one Canny thresholds at aperture 3), over CONTRAST_REF,
    clamped to CONTRAST_GAIN_RANGE. Counted in steps of 2 (about 1 ms at 960x540)."""
    dx = cv2.Sobel(grey, cv2.CV_16S, 1, 0)
    dy = cv2.Sobel(grey, cv2.CV_16S, 0, 1)
    m = cv2.add(cv2.convertScaleAbs(dx, alpha=0.5), cv2.convertScaleAbs(dy, alpha=0.5))  # (|dx| + |dy|) / 2
    c = np.cumsum(cv2.calcHist([m], [0], None, [256], (0, 256)).ravel())
    p90 = 2.0 * float(np.searchsorted(c, 0.9 * c[-1]))
    lo, hi = CONTRAST_GAIN_RANGE
    return float(min(hi, max(lo, p90 / CONTRAST_REF)))


@dataclass
class _FrameState:
    t: float
    size: tuple[int, int]  # working image (w, h)
    blur: np.ndarray  # blurred working grey image
    boxes: np.ndarray  # (N, 4) x, y, w, h, working px
    centres: np.ndarray  # (N, 2) box centres, working px
    contours: list  # N contours (for centroids, computed when needed)
    hists: list  # N L1-normalised float32 histograms
    level: np.ndarray | None  # levelling rotation (None = nadir)
    altitude: float | None
    low: np.ndarray | None = None  # low-resolution float32 image for phase correlation (lazy)


@register
class EdgesGroundSpeed(Pipeline):
    name = "groundspeed.edges"
    title = "Ground speed: Canny edge regions matched by histogram (Kochan et al., §2)"
    INTERMEDIATES = ("edges",)
    NEEDS = ("altitude",)
    PARAMS = [
        *stage(
            "prefilter",
            Int(
                "blur_ksize",
                5,
                1,
                31,
                step=2,
                unit="px",
                help="Gaussian blur kernel side on the working image (odd; even rounds up; 1 = none)",
            ),
            Float("blur_sigma", 1.2, 0.0, 10.0, step=0.1, unit="px", help="Gaussian sigma (0 = from the kernel size)"),
        ),
        *stage(
            "canny",
            Float(
                "canny_low",
                40.0,
                0.0,
                5000.0,
                step=1.0,
                help="hysteresis low threshold on the gradient magnitude (swapped if above high)",
            ),
            Float(
                "canny_high",
                100.0,
                0.0,
                5000.0,
                step=1.0,
                help="hysteresis high threshold (aperture 5 or 7 gives much larger gradients)",
            ),
            Enum("canny_aperture", "3", choices=("3", "5", "7"), help="Sobel aperture of Canny"),
            Bool("canny_l2", False, help="L2 gradient norm instead of L1"),
            Bool(
                "canny_adaptive",
                True,
                help="scale both thresholds with the frame's contrast (they are for a frame of typical contrast)",
            ),
        ),
        *stage(
            "regions",
            Float(
                "min_area",
                64.0,
                1.0,
                1e7,
                step=1.0,
                unit="px²",
                help="smallest region bounding-box area (input pixels)",
            ),
            Float(
                "max_area",
                40000.0,
                1.0,
                1e7,
                step=100.0,
                unit="px²",
                help="largest region bounding-box area (input pixels)",
            ),
            Int(
                "max_regions",
                120,
                4,
                5000,
                step=1,
                unit="regions",
                help="region cap: the strongest (longest contours) are kept",
            ),
        ),
        *stage(
            "histogram",
            Int("hist_bins", 32, 2, 256, step=1, unit="bins", help="grey-level histogram bins per region"),
            Enum(
                "hist_method",
                "correl",
                choices=HIST_METHODS,
                help="cv2.compareHist method, converted to a similarity (1 = identical)",
                resets=False,
            ),
            Float(
                "hist_threshold",
                0.95,
                -1.0,
                1.0,
                step=0.01,
                help="least similarity for a match (paper: 95 %)",
                resets=False,
            ),
        ),
        *stage(
            "motion",
            Enum(
                "predict",
                "previous",
                choices=("previous", "phasecorr", "none"),
                help="gate centre: previous "
                "estimate (phase correlation when none/failed), phase correlation, or no motion",
                resets=False,
            ),
            Float(
                "gate_px",
                24.0,
                1.0,
                1000.0,
                step=1.0,
                unit="px",
                help="search gate radius around a region's predicted position (input pixels)",
                resets=False,
            ),
            Float(
                "fit_tol_px",
                1.0,
                0.05,
                50.0,
                step=0.05,
                unit="px",
                help="RANSAC inlier tolerance of the similarity fit (input pixels)",
                resets=False,
            ),
            Int(
                "min_inliers",
                6,
                2,
                1000,
                step=1,
                unit="pairs",
                help="fewer inlier pairs than this: no estimate",
                resets=False,
            ),
            Bool(
                "subpixel",
                True,
                help="refine each match by sub-pixel patch alignment (else: contour centroids)",
                resets=False,
            ),
            Int(
                "work_width",
                960,
                160,
                8192,
                step=16,
                unit="px",
                help="frames wider than this are downscaled first (speed)",
            ),
        ),
    ]

    def __init__(self, params: dict[str, Any] | None = None, context: Context | None = None):
        self.want: set[str] = set()
        super().__init__(params, context)

    def reset(self) -> None:
        self._prev: _FrameState | None = None
        self._last: np.ndarray | None = None  # last fitted similarity (2x3, levelled ideal working px)
        self._last_dt = 0.0  # its frame interval

    # -- the step ----------------------------------------------------------------------------
    def step(self, frame: Frame) -> GroundSpeedResult:
        p = self.params
        timer = StageTimer()
        res = GroundSpeedResult(frame=frame.index, t_s=float(frame.t))
        img = frame.image
        H, W = img.shape[:2]

        # prefilter
        if img.ndim == 3:
            grey = cv2.cvtColor(img, cv2.COLOR_BGRA2GRAY if img.shape[2] == 4 else cv2.COLOR_BGR2GRAY)
        else:
            grey = img
        if grey.dtype != np.uint8:
            grey = np.clip(grey, 0, 255).astype(np.uint8)
        if W > p["work_width"]:
            ww = int(p["work_width"])
            wh = max(1, int(round(H * ww / W)))
            grey = cv2.resize(grey, (ww, wh), interpolation=cv2.INTER_AREA)
        else:
            ww, wh = W, H
        sx, sy = ww / W, wh / H
        s_lin = 0.5 * (sx + sy)
        k = int(p["blur_ksize"]) | 1
        blur = cv2.GaussianBlur(grey, (k, k), p["blur_sigma"]) if k > 1 else grey
        timer.lap("prefilter")

        # canny
        gain = contrast_gain(blur) if p["canny_adaptive"] else 1.0
        res.canny_thresholds = (p["canny_low"] * gain, p["canny_high"] * gain)
        edges = cv2.Canny(
            blur, *res.canny_thresholds, apertureSize=int(p["canny_aperture"]), L2gradient=bool(p["canny_l2"])
        )
        if "edges" in self.want:
            res.intermediates["edges"] = (
                edges if (ww, wh) == (W, H) else cv2.resize(edges, (W, H), interpolation=cv2.INTER_NEAREST)
            )
        timer.lap("canny")

        # regions
        boxes, contours = self._regions(edges, sx * sy)
        centres = boxes[:, :2] + (boxes[:, 2:] - 1.0) * 0.5
        if len(boxes):
            res.regions = (boxes / np.array([sx, sy, sx, sy])).astype(np.float32)
        timer.lap("regions")

        # histogram
        bins = int(p["hist_bins"])
        hists = []
        for x, y, w, h in boxes.astype(int).tolist():
            hh = cv2.calcHist([blur[y : y + h, x : x + w]], [0], None, [bins], (0, 256))
            hh *= 1.0 / (w * h)
            hists.append(hh)
        tel = frame.telemetry
        roll = tel.roll_deg if tel is not None and tel.roll_deg is not None else 0.0
        pitch = tel.pitch_deg if tel is not None and tel.pitch_deg is not None else 0.0
        cur = _FrameState(
            t=float(frame.t),
            size=(ww, wh),
            blur=blur,
            boxes=boxes,
            centres=centres,
            contours=contours,
            hists=hists,
            level=level_from_camera(roll, pitch) if (roll or pitch) else None,
            altitude=self.context.altitude_for(frame),
        )
        res.altitude_m = None if cur.altitude is None else float(cur.altitude)
        prev, self._prev = self._prev, cur
        last, self._last = self._last, None
        last_dt = self._last_dt
        if prev is None or prev.size != cur.size:
            res.note = (
                "first frame: nothing to compare with yet" if prev is None else "frame size changed: starting over"
            )
            timer.lap("histogram")
            res.timings_ms = timer.ms
            return res
        cam = self.context.camera.for_size(W, H) if self.context.camera is not None else CameraModel.default_for(W, H)
        camw = cam.for_size(ww, wh)
        u_prev = _ideal(prev.centres, camw, prev.level)
        u_cur = _ideal(cur.centres, camw, cur.level)
        gate = p["gate_px"] * s_lin
        mode = p["predict"]
        attempts = {"previous": ["previous", "phasecorr"], "phasecorr": ["phasecorr"], "none": ["none"]}[mode]
        if mode == "previous" and last is None:
            attempts = ["phasecorr"]
        out = None
        for how in attempts:
            pred = self._prediction(how, last, last_dt, prev, cur, camw)
            if pred is None:
                continue
            pairs = self._match(prev, cur, u_prev @ pred[:, :2].T + pred[:, 2], u_cur, gate)
            timer.lap("histogram")
            out = self._motion(prev, cur, pairs, u_prev, u_cur, camw, s_lin)
            timer.lap("motion")
            if out.get("M") is not None:
                break
        if out is None:  # pragma: no cover - every attempt list has a usable prediction
            out = {"note": "no prediction", "pairs": np.zeros((0, 2), int)}

        # results
        total = min(len(prev.boxes), len(cur.boxes))
        if "pts0" in out:
            m = np.column_stack((out["pts0"], out["pts1"]))
            m = (m + 0.5) / np.array([sx, sy, sx, sy]) - 0.5
            res.matches = m.astype(np.float32)
            res.prev_points = res.matches[:, :2].copy()
            res.points = res.matches[:, 2:].copy()
            res.inliers = out["inliers"]
        M = out.get("M")
        if M is None:
            res.note = out["note"]
            res.quality = 0
            res.timings_ms = timer.ms
            return res
        n_in = int(res.inliers.sum())
        self._last = M
        self._last_dt = cur.t - prev.t
        res.n_points = n_in
        res.quality = quality_0_255(n_in, total)
        t = M[:, 2]
        rot = math.degrees(math.atan2(M[1, 0], M[0, 0]))
        sc = math.hypot(M[0, 0], M[1, 0])
        res.flow_px = (float(t[0] * cam.f_px / camw.f_px), float(t[1] * cam.f_px / camw.f_px))
        res.rotation_deg = rot
        res.scale = sc
        h = cur.altitude
        dt = cur.t - prev.t
        if not dt > 0:
            res.note = f"frame time does not increase (dt = {dt:g} s): no velocity"
        elif h is None or not h > 0:
            res.note = "no altitude (give --altitude or telemetry): no metric velocity"
        else:
            res.dt_s = dt
            res.vx_mps, res.vy_mps = velocity_from_translation(t, camw.f_px, h, dt)
            res.yaw_rate_dps = -rot / dt
            res.climb_mps = float(h) * (1.0 - sc) / dt
        res.timings_ms = timer.ms
        return res

    # -- stages ------------------------------------------------------------------------------
    def _regions(self, edges: np.ndarray, area_scale: float) -> tuple[np.ndarray, list]:
        """Boxes (N, 4) of the strongest external contours that pass the area and border checks."""
        p = self.params
        contours, _ = cv2.findContours(edges, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        lo, hi = p["min_area"] * area_scale, p["max_area"] * area_scale
        cap = int(p["max_regions"])
        if not contours or lo > hi:
            return np.zeros((0, 4)), []
        lengths = np.fromiter(map(len, contours), np.int64, len(contours))
        # a contour spanning a w x h box has at least max(w, h) >= sqrt(w h) points
        order = np.flatnonzero(lengths >= math.sqrt(lo))
        order = order[np.argsort(-lengths[order], kind="stable")]
        hgt, wid = edges.shape
        boxes, kept = [], []
        for i in order.tolist():
            x, y, w, h = cv2.boundingRect(contours[i])
            a = w * h
            if a < lo or a > hi or x <= 0 or y <= 0 or x + w >= wid or y + h >= hgt:
                continue
            boxes.append((x, y, w, h))
            kept.append(contours[i])
            if len(boxes) >= cap:
                break
        return np.array(boxes, np.float64).reshape(-1, 4), kept

    def _prediction(
        self, how: str, last: np.ndarray | None, last_dt: float, prev: _FrameState, cur: _FrameState, camw: CameraModel
    ) -> np.ndarray | None:
        """The predicted similarity (2x3, levelled ideal working px) from the previous frame to this."""
        if how == "none":
            return np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
        if how == "previous":
            if last is None:
                return None
            dt = cur.t - prev.t
            k = dt / last_dt if dt > 0 and last_dt > 0 else 1.0  # constant velocity
            return np.column_stack((last[:, :2], last[:, 2] * k))
        for st in (prev, cur):
            if st.low is None:
                w, h = st.size
                s = min(1.0, _PC_WIDTH / w)
                st.low = cv2.resize(
                    st.blur, (max(8, int(round(w * s))), max(8, int(round(h * s)))), interpolation=cv2.INTER_AREA
                ).astype(np.float32)
                st.low -= float(st.low.mean())
        (dx, dy), resp = cv2.phaseCorrelate(prev.low, cur.low)
        A = last[:, :2] if last is not None else np.eye(2)
        if resp < _PC_MIN_RESPONSE:
            return np.column_stack((A, last[:, 2])) if last is not None else np.column_stack((A, np.zeros(2)))
        # the image shift, taken at the principal point, into levelled ideal pixels
        f = cur.size[0] / cur.low.shape[1]
        pp = np.array([[camw.cx, camw.cy]])
        t = _ideal(pp + (dx * f, dy * f), camw, cur.level)[0] - A @ _ideal(pp, camw, prev.level)[0]
        return np.column_stack((A, t))

    def _match(
        self, prev: _FrameState, cur: _FrameState, pred: np.ndarray, u_cur: np.ndarray, gate: float
    ) -> np.ndarray:
        """Mutual-best histogram matches inside the gate: (K, 2) indices (previous, current)."""
        n0, n1 = len(prev.boxes), len(cur.boxes)
        if n0 == 0 or n1 == 0:
            return np.zeros((0, 2), int)
        a, c = pred.astype(np.float32), u_cur.astype(np.float32)
        d2 = a[:, 0:1] - c[:, 0]  # in place: big temporaries are slow here
        d2 *= d2
        dy = a[:, 1:2] - c[:, 1]
        dy *= dy
        d2 += dy
        ii, jj = np.nonzero(d2 <= gate * gate)
        S = np.full((n0, n1), -np.inf)
        method = self.params["hist_method"]
        h0, h1, cmp, m = prev.hists, cur.hists, cv2.compareHist, _CV_METHOD[method]
        d = np.array([cmp(h0[i], h1[j], m) for i, j in zip(ii.tolist(), jj.tolist())], np.float64)
        S[ii, jj] = _similarity(d, method)
        best_j = S.argmax(axis=1)
        best_i = S.argmax(axis=0)
        i = np.arange(n0)
        ok = (best_i[best_j] == i) & (S[i, best_j] >= self.params["hist_threshold"])
        return np.column_stack((i[ok], best_j[ok]))

    def _motion(
        self,
        prev: _FrameState,
        cur: _FrameState,
        pairs: np.ndarray,
        u_prev: np.ndarray,
        u_cur: np.ndarray,
        camw: CameraModel,
        s_lin: float,
    ) -> dict:
        """Coarse fit, refinement, final fit (working pixels). Returns the pieces for the result."""
        p = self.params
        need = max(2, int(p["min_inliers"]))
        tol = float(p["fit_tol_px"]) * s_lin
        n = len(pairs)
        if n < need:
            return {"note": f"too few matched regions ({n}, need {need})", "pairs": pairs}
        if p["subpixel"]:
            Mc, inl_c = _fit(u_prev[pairs[:, 0]], u_cur[pairs[:, 1]], max(_COARSE_TOL_PX, 2.0 * tol))
            if Mc is None or inl_c.sum() < need:
                return {"note": f"no consistent motion among {n} matched regions", "pairs": pairs}
            pts0 = prev.centres[pairs[:, 0]].copy()
            pts1 = cur.centres[pairs[:, 1]].copy()
            keep = np.flatnonzero(inl_c)
            c0 = np.round(pts0[keep])  # patch centres on the pixel grid
            pred = _from_ideal(_ideal(c0, camw, prev.level) @ Mc[:, :2].T + Mc[:, 2], camw, cur.level)
            q0, q1, ok, moments = _refine(prev.blur, cur.blur, c0, pred)
            pts0[keep[ok]] = q0[ok]
            pts1[keep[ok]] = q1[ok]
            valid = np.zeros(n, bool)
            valid[keep[ok]] = True
            mom = np.zeros((n, 2, 4))
            mom[keep[ok]] = moments[ok]
        else:
            pts0 = np.array([prev.contours[i].reshape(-1, 2).mean(0) for i in pairs[:, 0]]).reshape(-1, 2)
            pts1 = np.array([cur.contours[j].reshape(-1, 2).mean(0) for j in pairs[:, 1]]).reshape(-1, 2)
            valid = np.ones(n, bool)
        out = {"pairs": pairs, "pts0": pts0, "pts1": pts1, "inliers": np.zeros(n, bool)}
        vi = np.flatnonzero(valid)
        if len(vi) < need:
            out["note"] = f"too few refined matches ({len(vi)} of {n}, need {need})"
            return out
        u0 = _ideal(pts0[vi], camw, prev.level)
        M, inl = _fit(u0, _ideal(pts1[vi], camw, cur.level), tol)
        if M is None or inl.sum() < need:
            out["note"] = f"only {0 if M is None else int(inl.sum())} inliers among {len(vi)} matches (need {need})"
            return out
        if p["subpixel"]:
            # a translation-only patch alignment under rotation/zoom J = M - I measures
            # d + G^-1 sum(g g^T J (x - c)) (see _refine): remove that, fit again
            J = (M[:, :2] - np.eye(2)).reshape(-1)  # J00, J01, J10, J11
            pts1[vi] -= mom[vi] @ J
            M2, inl2 = _refit(u0, _ideal(pts1[vi], camw, cur.level), inl, tol)
            if M2 is not None and inl2.sum() >= need:
                M, inl = M2, inl2
        out["inliers"][vi[inl]] = True
        out["M"] = M
        return out
