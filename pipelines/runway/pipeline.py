"""``runway``: alignment of a nose-camera frame to a runway reference, and the synthetic-vision
overlay geometry, after the synthetic-vision auto-land paper (a synthetic vision overlay for UAV
auto-land procedures; its text gives no title or authors). Section numbers are the paper's. The
pipeline's parameters are declared in parameters.py, its per-frame result in result.py.

Per frame:

1. pre-processing (§II): grey (Y = 0.299 R + 0.587 G + 0.114 B), median filter; Canny and the
   probabilistic-Hough edge lines only when asked for (``hough``, the ``edges`` view);
2. a *pre-warp* of the anchor (the reference, or a key-frame: anchors.py) by the prediction H0
   (tracking: the previous frame's H moved on by the last motion, ``predict`` =
   ``constant-velocity``, or that H alone, ``last``; after a loss: the last estimate; at the
   start: identity, or a scaling when the sizes differ), so the patches compared are nearly
   aligned even when the view has rotated, scaled or moved in perspective;
3. Harris corners (§III.A) of the frame (when tracking, only in the region a predicted
   reference corner can reach); the reference's corners (detected once on the reference) are
   carried into the frame by H0;
4. NCC (or SSD) matching of the two corner sets within ``search_radius`` (``acquire_radius``
   when there is no prediction), one-to-one by mutual best, with a distinctiveness (ratio) test
   beyond the paper (``ncc_ratio``), then sub-pixel re-centring (matching.py); a match's
   reference pixel is H0^-1 of its pre-warped position, so the pairs relate reference pixels to
   frame pixels directly (no chaining of H);
5. RANSAC + normalized DLT (§III.D-E, homography.py), or OpenCV's RANSAC / USAC_MAGSAC;
6. after an acquisition (no prediction) the frame is matched once more with the fresh H as
   the pre-warp and the tracking radius, which turns a rough first estimate into an accurate one.
   With ``matcher`` = ``orb`` or ``sift`` (beyond the paper: features invariant to rotation and
   scale, matched over the whole image, gated by the prediction when tracking) that second pass
   is the pre-warped NCC pass (``refine_ncc``): the features find the view, the Harris/NCC
   matches give the sub-pixel accuracy the features lack;
7. the estimate is accepted when it has at least ``min_inliers`` inliers and is not degenerate;
   otherwise the row says ``ok = 0`` (a clean "no estimate") and tracking resets: the next frame
   is *re-acquired* (``reacquire``): matched against the last anchor around the last estimate
   with ``acquire_radius`` (ORB / SIFT: their features, gated there), and only after
   ``reacquire_frames`` lost frames does it start over from the reference;
7a. after an accepted estimate, the key-frame decision (anchors.py, ``keyframes``): when the
   frame's scale against the anchor leaves [1/``key_scale``, ``key_scale``] or its inliers
   fall below ``key_inliers``, the frame becomes the anchor, its H the key-frame's H; with
   ``drift_check`` that H is first re-estimated with the reference's own corners matched in
   reference coordinates pooled in (anchors.reference_matches);
8. the MSE between the reference warped by H and the frame (§IV, grey levels^2, over the pixels
   the warped reference covers);
9. with a runway description: the outline, threshold, centreline extended toward the camera and
   the touchdown point mapped by H (past the threshold: the part of the runway in view,
   geometry.map_runway); the flight-path marker (the principal point: the telemetry CSV
   carries attitude, not the velocity vector, so the camera boresight stands in for
   the flight path) and the aim point's lateral and vertical deviation from it in pixels and in
   degrees (positive = aim point right of / below the marker);
10. optionally (``epipolar``) the fundamental matrix between the previous and the current frame
    from NCC matches of their corners (epipolar.py), its inliers and epipoles.

A reference of another size than the frames starts from the scaling that maps it onto the
frame (the same field of view assumed). Without a reference image the *first frame* becomes the
reference (the paper's "reference frame" case): its own row has H = identity, and it stays the
reference across resets (seeks). A runway description needs a reference image (its pixels are
reference pixels).

Where the paper is vague or wrong (decisions): the Harris threshold is relative to the strongest
response (harris.py); NCC is computed for all pairs within a radius, not literally for all
pairs, since the search radius is what makes NCC (which is not rotation or scale invariant)
usable at all, and the pre-warp is what makes a small radius enough; "refined on all inliers"
includes a geometric refinement (homography.py); the paper's "root mean square error (MSE)"
is reported as the mean *squared* error, the quantity its figures call MSE.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from ..base import Frame, InputError, Pipeline, StageTimer, register
from ..camera import CameraModel
from . import epipolar, harris, matching, preprocess
from .anchors import Anchor, Reference, local_scale, reference_matches
from .geometry import RunwaySpec, map_runway
from .homography import ransac_homography, transfer
from .parameters import PARAMS
from .result import RunwayResult


def _sane(H: np.ndarray | None) -> bool:
    """Finite and far from singular. The determinant of the whole H (h22 = 1) is used: that of
    its upper-left 2 x 2 block is tiny for the strong perspective of a low approach view."""
    if H is None or not np.all(np.isfinite(H)) or abs(H[2, 2]) <= 1e-12:
        return False
    d = np.linalg.det(H / H[2, 2])
    return 1e-6 < abs(d) < 1e6


@register
class RunwayAlignment(Pipeline):
    name = "runway"
    title = "Runway alignment: Harris + NCC + RANSAC/DLT homography, synthetic-vision overlay for UAV auto-land"
    PARAMS = PARAMS
    INTERMEDIATES = ("edges", "harris_response", "warped_reference")
    NEEDS = ()

    def reset(self) -> None:
        extra = self.context.extra
        ref = extra.get("reference")
        rw = extra.get("runway")
        if rw is not None and not isinstance(rw, RunwaySpec):
            raise InputError("runway: expected a loaded runway description")
        if ref is not None:
            if not isinstance(ref, np.ndarray) or ref.ndim not in (2, 3) or ref.dtype != np.uint8:
                raise InputError("reference: expected a BGR uint8 image")
        if rw is not None and ref is None:
            raise InputError("--runway needs --reference: the runway's pixels are pixels of the reference image")
        if rw is not None:
            W, Hh = ref.shape[1], ref.shape[0]
            if tuple(rw.reference_size) != (W, Hh):
                where = f"{rw.source}: " if rw.source else "runway JSON: "
                raise InputError(
                    f"{where}reference_size is {rw.reference_size[0]}x{rw.reference_size[1]} px "
                    f"but the reference image is {W}x{Hh} px"
                )
        self._runway: RunwaySpec | None = rw
        if ref is None and getattr(self, "_own_reference", False):
            ref = self._ref_image  # a reference frame taken earlier survives a reset (seek)
        else:
            self._own_reference = False
        self._ref_image = ref
        self._ref: Reference | None = None
        self._ref_key = None
        self._track_ref: Anchor | None = None  # the reference as a tracked frame's anchor
        self._track_key = None
        self._H: np.ndarray | None = None  # the last frame's estimate (tracking)
        self._H_before: np.ndarray | None = None  # the one before (motion prediction)
        self._last_H: np.ndarray | None = None  # the last accepted estimate (re-acquisition)
        self._anchor: Anchor | None = None  # a key-frame, or None: the reference
        self._lost = 0  # frames without an estimate since the last one
        self._pending = None  # a key-frame decided on, built when the next frame needs it
        self._prev_gray: np.ndarray | None = None
        self._prev_corners: np.ndarray | None = None
        self._ws = preprocess.Workspace()

    # -- helpers -------------------------------------------------------------------------------
    def _reference(self) -> Reference | None:
        if self._ref_image is None:
            return None
        p = self.params
        key = tuple(
            p[k]
            for k in (
                "median_kernel",
                "patch",
                "harris_window",
                "harris_k",
                "corner_response",
                "corner_threshold",
                "nms_radius",
                "max_corners",
                "matcher",
            )
        )
        if self._ref is None or key != self._ref_key:
            self._ref = Reference(self._ref_image, p)
            self._ref_key = key
            self._anchor = None
        return self._ref

    def _mode_params(self, tracked: bool) -> dict:
        """The parameters of a frame's mode: at acquisition (no prediction) as set; while
        tracking or re-acquiring the patch side and the median filter are ``track_patch`` and
        ``track_median_kernel``. Acquisition compares patches across the whole viewpoint change
        between reference and frame, where a small, smoothed patch suffers least from the
        distortion; a tracked frame is compared with an anchor pre-warped onto it, where the
        distortion is gone and a larger patch of unfiltered grey places each match more precisely.
        A median filter rounds the fine texture it keeps differently at the anchor's and at the
        frame's scale, and along an approach that scale grows in one direction, so its shift
        does not average out over a chain of key-frames. Measured on eight generated whole
        approaches (seeds 7, 11, 13, 23, 31, 37, 41, 43 of ``whole_approach``; the defaults
        were chosen there, docs/runway.md has the figures)."""
        p = self.params
        if not tracked:
            return p
        return dict(p, patch=p["track_patch"], median_kernel=p["track_median_kernel"])

    def _track_reference(self, ref: Reference, p: dict) -> Anchor:
        """The reference as the anchor of a tracked frame: its grey filtered with the tracking
        mode's median kernel and its corners kept clear of the border by that mode's patch
        (the reference itself when both are those of acquisition)."""
        if int(p["median_kernel"]) == int(self.params["median_kernel"]) and p["patch"] == self.params["patch"]:
            return ref
        key = (ref, int(p["median_kernel"]), int(p["patch"]))
        if self._track_ref is None or self._track_key != key:
            gray = preprocess.median(ref.gray_raw, int(p["median_kernel"]))
            self._track_ref, self._track_key = Anchor(gray, p), key
        return self._track_ref

    def _initial(self, ref: Reference, w: int, h: int) -> np.ndarray:
        """Identity for equal sizes, else the scaling that maps the reference onto the frame."""
        if (ref.w, ref.h) == (w, h):
            return np.eye(3)
        sx, sy = w / ref.w, h / ref.h
        return np.array([[sx, 0, 0.5 * sx - 0.5], [0, sy, 0.5 * sy - 0.5], [0, 0, 1.0]])

    def _estimate(self, src: np.ndarray, dst: np.ndarray, seed: int):
        p = self.params
        if len(src) < 4:
            return None, np.zeros(len(src), bool)
        est = p["estimator"]
        if est == "own":
            return ransac_homography(
                src,
                dst,
                tol=float(p["ransac_px"]),
                max_iters=int(p["ransac_iters"]),
                confidence=float(p["confidence"]),
                seed=seed,
                refine=bool(p["refine"]),
            )
        method = cv2.RANSAC if est == "opencv-ransac" else cv2.USAC_MAGSAC
        H, m = cv2.findHomography(
            np.float32(src),
            np.float32(dst),
            method,
            float(p["ransac_px"]),
            maxIters=int(p["ransac_iters"]),
            confidence=float(p["confidence"]),
        )
        if H is None or m is None:
            return None, np.zeros(len(src), bool)
        return H / H[2, 2], m.reshape(-1).astype(bool)

    def _match_patches(
        self, ref: Anchor, gray: np.ndarray, fc: np.ndarray, H0: np.ndarray, radius: float, tm: StageTimer, p: dict
    ):
        """One pre-warped NCC/SSD pass: (reference px, frame px, scores); ``p``: the parameters
        of the mode (:meth:`_mode_params`).

        The reference corners are carried into the frame by H0 (rounded to integer pixels),
        and their patches are sampled from the reference through H0^-1, i.e. from the
        reference pre-warped by H0 (matching.sample_patches)."""
        h, w = gray.shape[:2]
        half = int(p["patch"]) // 2
        q = transfer(H0, ref.pts)
        ok = matching.inside(q, w, h, half + 3)
        Hi = np.linalg.inv(H0)
        qi = np.rint(q[ok])
        # the patch must come from inside the reference (no border fill)
        corners_ok = np.ones(len(qi), bool)
        for dx, dy in ((-half, -half), (half, -half), (half, half), (-half, half)):
            back = transfer(Hi, qi + [dx, dy])
            corners_ok &= matching.inside(back, ref.w, ref.h, 0)
        qi = qi[corners_ok]
        tm.lap("warp")
        if len(qi) == 0 or len(fc) == 0:
            return np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0, np.float32)
        Pa = matching.sample_patches(ref.gray, qi, Hi, half)
        Pb = matching.gather(gray, fc, half)
        ia, ib, sc = matching.match_patches(
            qi,
            Pa,
            fc,
            Pb,
            radius=radius,
            method="ssd" if p["matcher"] == "ssd" else "ncc",
            min_score=float(p["min_ncc"]),
            max_ssd=float(p["max_ssd"]),
            ratio=float(p["ncc_ratio"]),
            image_area=float(w * h),
        )
        a, b = qi[ia], fc[ib].astype(np.float64)
        if p["subpixel"] and len(a):
            b2, good = matching.refine_subpixel(Pa[ia], gray, b, half=half, search=2)
            a, b, sc = a[good], b2[good], sc[good]
        tm.lap("match")
        return transfer(Hi, a), b, sc

    def _match_features(self, ref: Reference, gray: np.ndarray, H0: np.ndarray | None, radius: float, tm: StageTimer):
        p = self.params
        fn = matching.orb_features if p["matcher"] == "orb" else matching.sift_features
        pb, db = fn(gray, int(p["max_corners"]) * 2)
        pa, da = ref.features
        tm.lap("corners")
        ia, ib = matching.match_descriptors(da, db, p["matcher"])
        a, b = pa[ia].astype(np.float64), pb[ib].astype(np.float64)
        if H0 is not None and len(a):
            near = np.linalg.norm(transfer(H0, a) - b, axis=1) <= radius
            a, b = a[near], b[near]
        tm.lap("match")
        return a, b, np.ones(len(a), np.float32), pb

    def _frame_corners(self, gray: np.ndarray, pts: np.ndarray, H0: np.ndarray | None, p: dict):
        """Harris corners of the frame and the response. With a prediction ``H0`` (tracking),
        only in the region where an anchor corner ``pts`` can find a partner (the sky of an
        approach view, say, holds none): around the predicted anchor corners."""
        h, w = gray.shape[:2]
        half = int(p["patch"]) // 2
        x0, y0, x1, y1 = 0, 0, w, h
        if H0 is not None:
            q = transfer(H0, pts)
            q = q[matching.inside(q, w, h, 0)]
            if len(q):
                m = int(p["search_radius"]) + half + 8
                x0, y0 = max(0, int(q[:, 0].min()) - m), max(0, int(q[:, 1].min()) - m)
                x1, y1 = min(w, int(q[:, 0].max()) + m + 1), min(h, int(q[:, 1].max()) + m + 1)
        roi = gray[y0:y1, x0:x1]
        resp = harris.response(
            roi, window=int(p["harris_window"]), k=float(p["harris_k"]), kind=p["corner_response"], ws=self._ws
        )
        fc, _ = harris.corners(
            roi,
            threshold=float(p["corner_threshold"]),
            nms_radius=int(p["nms_radius"]),
            max_corners=int(p["max_corners"]),
            border=half + 4,
            resp=resp,
            ws=self._ws,
        )
        fc = fc + np.float32([x0, y0])
        if "harris_response" not in self.want:
            return fc, None
        if (x0, y0, x1, y1) != (0, 0, w, h):
            full = np.zeros((h, w), np.float32)
            full[y0:y1, x0:x1] = resp
            return fc, full
        return fc, resp.copy()  # the workspace buffer is reused by later corner searches

    def _predict(self) -> np.ndarray:
        """The prediction of this frame's H when tracking: the last estimate, moved on by the
        motion between the last two frames (``predict`` = ``constant-velocity``: M = H1 H0^-1,
        prediction M H1). Along an approach the ground near the bottom of the view moves
        tens of pixels per frame, more than the search radius, while the motion itself changes
        slowly. On whole generated approaches (``uavtune bench runway``, 2026-12-24) it takes the
        error below 150 m from 5.2 to 4.8 px and the frames within 3 px from 84 to 86 %."""
        if self.params["predict"] != "constant-velocity" or self._H_before is None:
            return self._H
        M = self._H @ np.linalg.inv(self._H_before)
        Hp = M @ self._H
        return Hp / Hp[2, 2] if _sane(Hp) else self._H

    def _scale_point(self, ref: Reference) -> np.ndarray:
        """Where the frame's scale against the reference is measured: the touchdown aim point
        with a runway description, else the reference's centre (reference pixels)."""
        if self._runway is not None:
            return np.asarray(self._runway.touchdown, np.float64).reshape(2)
        return np.array([(ref.w - 1) / 2.0, (ref.h - 1) / 2.0])

    def _update_anchor(self, res: RunwayResult, anchor: Anchor, ref: Reference, gray: np.ndarray, index: int) -> None:
        """The key-frame decision after an accepted estimate (anchors.py): a new key-frame when
        the frame's scale against the anchor leaves [1/key_scale, key_scale] or its inliers fall
        below key_inliers. The key-frame is built when the next frame needs it (a single image
        pays nothing for it)."""
        p = self.params
        ks = float(p["key_scale"])
        x = self._scale_point(ref)
        s_anchor = local_scale(res.H @ anchor.Hi, transfer(anchor.H, x[None])[0])
        weak = res.n_inliers < int(p["key_inliers"]) and index - anchor.index >= 2
        if weak or s_anchor > ks or s_anchor < 1.0 / ks:
            inl = res.inliers
            self._pending = (gray.copy(), res.H.copy(), res.ref_points[inl], res.points[inl], index)

    def _build_anchor(self, res: RunwayResult, ref: Reference, p: dict) -> None:
        """Build the pending key-frame (taken from the previous frame) with the tracking mode's
        parameters ``p``. With ``drift_check`` its H is re-estimated from that frame's inliers
        pooled with the reference's own corners matched in reference coordinates
        (anchors.reference_matches); ``res.drift_px`` says how far that moved the aim point,
        ``res.n_reference`` how many reference corners were inliers."""
        gray, H, src, dst, index = self._pending
        self._pending = None
        if p["drift_check"]:
            ra, rb = reference_matches(self._track_reference(ref, p), gray, H, p, ws=self._ws)
            n = len(src)
            H2, inl2 = self._estimate(np.vstack((src, ra)), np.vstack((dst, rb)), seed=index * 7 + 5)
            if H2 is not None and _sane(H2) and inl2.sum() >= n:
                x = self._scale_point(ref)[None]
                res.drift_px = float(np.linalg.norm(transfer(H2, x) - transfer(H, x)))
                res.n_reference = int(inl2[n:].sum())
                if self._H is not None and np.allclose(self._H, H):
                    self._H = H2 / H2[2, 2]
                H = H2 / H2[2, 2]
        self._anchor = Anchor(gray, p, H, index, len(src), ws=self._ws)

    # -- the step ------------------------------------------------------------------------------
    def step(self, frame: Frame) -> RunwayResult:
        p = self.params
        tm = StageTimer()
        img = frame.image
        h, w = img.shape[:2]
        res = RunwayResult(frame=frame.index, t_s=frame.t, frame_size=(w, h))
        tracking = bool(p["tracking"]) and self._H is not None
        reacquire = not tracking and bool(p["tracking"]) and bool(p["reacquire"]) and self._last_H is not None
        q = self._mode_params(tracking or reacquire)  # patch side and median filter of this mode
        gray_raw, gray = preprocess.gray_median(img, int(q["median_kernel"]), self._ws)
        tm.lap("prepare")

        if self._ref_image is None:  # the first frame becomes the reference
            self._ref_image = img.copy()
            self._own_reference = True
            gray_raw, gray = gray_raw.copy(), gray.copy()
            ref = self._reference()
            res.H, res.ok, res.mode = np.eye(3), True, "reference"
            res.reference_size = (ref.w, ref.h)
            res.note = "no reference image: this frame is the reference"
            res.mse = 0.0 if p["mse"] else None
            self._H = np.eye(3) if p["tracking"] else None
            self._finish(res, gray, gray_raw, None, tm, frame)
            return res
        ref = self._reference()
        res.reference_size = (ref.w, ref.h)
        feature = p["matcher"] in ("orb", "sift")
        if tracking and self._pending is not None:
            self._build_anchor(res, ref, q)
        if tracking or reacquire:  # the last anchor, predicted by the last estimate
            anchor = self._anchor or self._track_reference(ref, q)
            H0 = self._predict() if tracking else self._last_H
        else:  # from the start: the reference, the initial scaling
            anchor, self._anchor, self._pending = ref, None, None
            H0 = self._initial(ref, w, h)
        H0a = H0 @ anchor.Hi  # anchor pixels -> frame pixels
        res.mode = "track" if tracking else ("re-acquire" if reacquire else "acquire")
        res.keyframe = anchor.index
        res.keyframe_H = None if anchor.is_reference else anchor.H.copy()
        # ORB / SIFT find the view when there is no prediction; when tracking (and refine_ncc)
        # the prediction is what they would give, and the pre-warped NCC pass alone follows it
        features_first = feature and not (tracking and p["refine_ncc"])

        # corners of the frame (also kept for the epipolar step)
        fc = np.zeros((0, 2), np.float32)
        resp = None
        if not features_first:
            fc, resp = self._frame_corners(gray, anchor.pts, H0a if tracking else None, q)
            tm.lap("corners")
        passes = int(p["passes"]) if tracking else 1 + 1  # acquisition: + one pre-warped pass
        if features_first and p["refine_ncc"]:
            passes = max(passes, 2)
        radius = float(p["search_radius"]) if tracking else float(p["acquire_radius"])
        H, inl, a, b, sc = None, np.zeros(0, bool), np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0)
        hc = fc
        for k in range(passes):
            if not features_first or (k > 0 and p["refine_ncc"]):
                if features_first and k == 1:
                    hc, _ = self._frame_corners(gray, anchor.pts, None, q)
                    tm.lap("corners")
                a_k, b_k, sc_k = self._match_patches(anchor, gray, hc, H0a, radius, tm, q)
                a_k = anchor.to_reference(a_k)
            else:
                gate = H0a if (tracking or reacquire or k > 0) else None
                a_k, b_k, sc_k, fc = self._match_features(anchor, gray, gate, radius, tm)
                a_k = anchor.to_reference(a_k)
            H_k, inl_k = self._estimate(a_k, b_k, seed=frame.index * 7 + k)
            tm.lap("estimate")
            if H_k is None or not _sane(H_k) or inl_k.sum() < int(p["min_inliers"]):
                if k == 0 or H is None:
                    H, inl, a, b, sc = (H_k if _sane(H_k) else None), inl_k, a_k, b_k, sc_k
                break
            H, inl, a, b, sc = H_k, inl_k, a_k, b_k, sc_k
            H0a = H @ anchor.Hi
            radius = float(p["search_radius"])
        res.corners = fc
        res.ref_points, res.points, res.scores = a, b, np.asarray(sc, np.float32)
        res.inliers = inl
        res.n_matches = int(len(a))
        res.n_inliers = int(inl.sum())
        if H is not None and _sane(H) and res.n_inliers >= int(p["min_inliers"]):
            res.H, res.ok = H / H[2, 2], True
            self._H_before = self._H if tracking else None
            self._H = res.H.copy() if p["tracking"] else None
            self._last_H, self._lost = (res.H.copy() if p["tracking"] else None), 0
            res.scale = local_scale(res.H, self._scale_point(ref))
            if p["tracking"] and p["keyframes"]:
                # a key-frame serves tracked frames: after an acquisition, the tracking mode's grey
                kg = gray if (tracking or reacquire) else preprocess.median(gray_raw, int(p["track_median_kernel"]))
                self._update_anchor(res, anchor, ref, kg, frame.index)
        else:
            if res.n_matches < 4:
                res.note = f"no estimate: only {res.n_matches} matches"
            elif H is None or not _sane(H):
                res.note = f"no estimate: no consistent homography among {res.n_matches} matches"
            else:
                res.note = f"no estimate: {res.n_inliers} inliers < min_inliers {int(p['min_inliers'])}"
            if tracking:
                res.note += " (tracking reset)"
            self._H = self._H_before = None
            self._lost += 1
            if self._lost > int(p["reacquire_frames"]):  # start over from the reference
                self._last_H, self._anchor, self._pending = None, None, None
        if resp is not None:
            res.intermediates["harris_response"] = resp
        self._finish(res, gray, gray_raw, fc, tm, frame)
        return res

    def _finish(
        self, res: RunwayResult, gray: np.ndarray, gray_raw: np.ndarray, fc, tm: StageTimer, frame: Frame
    ) -> None:
        p = self.params
        h, w = gray.shape[:2]
        ref = self._reference()
        if res.ok and res.H is not None:
            if p["mse"] and res.mode != "reference":
                res.mse = self._mse(ref.gray_raw, gray_raw, res.H)
                tm.lap("mse")
            if "warped_reference" in self.want:
                res.intermediates["warped_reference"] = cv2.warpPerspective(
                    self._ref_image, res.H, (w, h), flags=cv2.INTER_LINEAR
                )
            if self._runway is not None:
                m = map_runway(res.H, self._runway, w, h)
                if m is None:
                    res.note = (res.note + "; " if res.note else "") + "runway maps behind the camera"
                else:
                    res.outline, res.threshold, res.centreline = m.outline, m.threshold, m.centreline
                    res.extended_centreline, res.touchdown = m.extended, m.touchdown
        cam = (self.context.camera or CameraModel.default_for(w, h)).for_size(w, h)
        res.fpm = np.array([cam.cx, cam.cy])
        if res.touchdown is not None:
            d = res.touchdown - res.fpm
            res.deviation_px = (float(d[0]), float(d[1]))
            res.deviation_deg = (
                math.degrees(math.atan2(res.touchdown[0] - cam.cx, cam.fx)),
                math.degrees(math.atan2(res.touchdown[1] - cam.cy, cam.fy)),
            )
        if p["hough"] or "edges" in self.want:
            # the edges of the pre-processed grey (median_kernel), whichever grey the mode matched
            eg = gray if res.mode in ("acquire", "reference") else preprocess.median(gray_raw, int(p["median_kernel"]))
            e = preprocess.edges(eg, float(p["canny_low"]), float(p["canny_high"]))
            if "edges" in self.want:
                res.intermediates["edges"] = e
            if p["hough"]:
                res.hough_lines = preprocess.hough_lines(e)
            tm.lap("edges")
        if p["epipolar"]:
            if fc is None or p["matcher"] not in ("ncc", "ssd"):
                fc, _ = harris.corners(
                    gray,
                    window=int(p["harris_window"]),
                    k=float(p["harris_k"]),
                    kind=p["corner_response"],
                    threshold=float(p["corner_threshold"]),
                    nms_radius=int(p["nms_radius"]),
                    max_corners=int(p["max_corners"]),
                    border=int(p["patch"]) // 2 + 4,
                    ws=self._ws,
                )
            self._epipolar(res, gray, fc, frame)
            tm.lap("epipolar")
        res.timings_ms = tm.ms

    def _mse(self, ref_gray: np.ndarray, gray: np.ndarray, H: np.ndarray) -> float | None:
        """Mean squared grey difference between the reference warped by H and the frame, over
        the frame pixels the warped reference covers (not within a pixel of its edge)."""
        h, w = gray.shape[:2]
        ws = self._ws
        warped = cv2.warpPerspective(
            ref_gray,
            H,
            (w, h),
            dst=ws.get("mse_warp", (h, w), np.uint8),
            flags=cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=0,
        )
        rh, rw = ref_gray.shape[:2]
        rect = np.array([[0, 0], [rw - 1, 0], [rw - 1, rh - 1], [0, rh - 1]], np.float64)
        wq = rect @ H[2, :2] + H[2, 2]
        mask = ws.get("mse_mask", (h, w), np.uint8)
        if np.all(wq > 1e-9):  # the reference's outline, mapped: a convex polygon
            mask[...] = 0
            poly = np.round(transfer(H, rect) * 16).astype(np.int32)
            cv2.fillConvexPoly(mask, poly, 255, cv2.LINE_8, 4)
        else:
            ones = ws.get("mse_ones", (rh, rw), np.uint8)
            ones[...] = 255
            cv2.warpPerspective(
                ones, H, (w, h), dst=mask, flags=cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=0
            )
        mask = cv2.erode(mask, None, dst=ws.get("mse_mask2", (h, w), np.uint8))
        n = cv2.countNonZero(mask)
        if n == 0:
            return None
        return float(cv2.norm(gray, warped, cv2.NORM_L2SQR, mask) / n)

    def _epipolar(self, res: RunwayResult, gray: np.ndarray, fc: np.ndarray, frame: Frame) -> None:
        p = self.params
        prev, pc = self._prev_gray, self._prev_corners
        self._prev_gray, self._prev_corners = gray.copy(), fc
        if prev is None or prev.shape != gray.shape or pc is None or len(pc) < 8 or len(fc) < 8:
            return
        half = int(p["patch"]) // 2
        ia, ib, _ = matching.match_patches(
            pc,
            matching.gather(prev, pc, half),
            fc,
            matching.gather(gray, fc, half),
            radius=2.0 * float(p["search_radius"]),
            min_score=float(p["min_ncc"]),
            ratio=float(p["ncc_ratio"]),
            image_area=float(gray.size),
        )
        a, b = pc[ia].astype(np.float64), fc[ib].astype(np.float64)
        if p["subpixel"] and len(a):
            b, good = matching.refine_subpixel(matching.gather(prev, a, half), gray, b, half=half, search=2)
            a, b = a[good], b[good]
        est = epipolar.estimate(a, b, method=p["epipolar_estimator"], tol=float(p["epipolar_px"]), seed=frame.index)
        res.epi_prev, res.epi_points, res.epi_inliers = a, b, est["inliers"]
        res.F = est["F"]
        res.epipole_prev, res.epipole = est["e1"], est["e2"]
        res.f_degenerate = bool(est["degenerate"])
