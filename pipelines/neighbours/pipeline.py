"""``neighbours``: neighbour UAVs from an onboard camera, after §4 and §5 of the thesis
"Implementation of a computer vision algorithm for onboard detection of unmanned aircraft".

Per frame: the ONNX detector (``detector.py``: any YOLO-family export, layout recognised from its
shapes), the track filter (``tracking.py``: the thesis' nearest-UAV filter or a Kalman tracker with
ByteTrack's two-stage association), each UAV's position in the observer's body frame
(``geometry.py``, §4.3: X forward, Y left, Z up, metres) and the leader-follower command
(``follower.py``, §5.2).

The model: parameter ``model`` (``--model F.onnx`` or a preset). pipelines/ knows no default
path: the app fills in the project's own one-class UAV detector when ``model`` is empty (so
``classes`` may stay empty), and a caller (tests, benchmarks) may instead put any callable
``image_bgr -> Detections`` in ``context.extra["detector"]`` (e.g. truth boxes of a generated
scene). With neither, the pipeline refuses to start ("no model: pass --model").

Thresholds: boxes scoring below ``confidence`` are dropped, except that the Kalman tracker also
receives boxes down to ``low_confidence`` for its second association stage (they continue tracks
but never start one). Reported rows are the confirmed tracks seen in this frame; tracks held until
``lost_timeout_s`` are in the result with ``seen = False`` (drawn dimmed, not written to CSV).

Defaults differ from the paper where the benchmark (benchmarks/neighbours_bench.py) says so: the
tracker is ``kalman`` (same ID switches as the thesis' filter on crossing scenes, about 25 points more
coverage since it keeps low-score boxes and predicts through misses) and ``min_hits`` is 2 (a
one-frame false positive never becomes a UAV; the paper reports a UAV from its first box: 1).
Positions use ``ranging="angular"`` (exact off axis and under distortion; the thesis' d = f L / l is
``ranging="seed"``). ``object_width_m`` is the width L the box is read against. §4.3 relies on a
"relatively round" UAV whose box width does not depend on its orientation (a guard ring or round
shroud: L = its diameter; the benchmark's truth-box ranging error is then 0.2 %). An open X / +
quadcopter shows a width that changes with its yaw (about +-10 %) and the box alone cannot tell the
yaw, so fixed-width ranging is good to about 4 % there; its best L is the median apparent width
(about D * 0.9 + 2 r) rather than the tip-to-tip span D + 2 r. The width is the UAV's own outline
inside its box where the background is plain (``range_from = extent``, ``extent.py``; a box drawn as
loosely as the labels a detector learnt from reads the UAV nearer), else the box's.
"""

from __future__ import annotations

import os
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..base import Frame, InputError, Pipeline, StageTimer, register
from ..camera import CameraModel
from .detector import Detections, Detector
from .extent import ExtentMemory, outline
from .follower import Follower, FollowerCommand, image_offset
from .geometry import relative_position
from .parameters import PARAMS, parse_classes
from .tracking import make_tracker
from .verifier import Verifier

NO_MODEL = "no model: pass --model F.onnx (a YOLO-family ONNX detector; e.g. YOLOX-nano with --set classes=4)"


@dataclass
class NeighbourTrack:
    """One UAV in one frame. Box in frame pixels (pixel-centre convention); position in the
    observer's body frame (X forward, Y left, Z up, m)."""

    track_id: int
    box: tuple[float, float, float, float]  # x1, y1, x2, y2
    confidence: float
    seen: bool  # a detection updated it in this frame
    hits: int
    age_s: float  # since the track started
    xyz_m: tuple[float, float, float]
    range_m: float
    bearing_deg: float  # atan2(Y, X): positive to the left
    elevation_deg: float  # positive up
    p_uav: float = float("nan")  # the verifier's P(UAV) over its detections, verify_stat (nan: no verifier ran)
    held: bool = False  # reported by the verifier's hold while its P(UAV) is under verify
    #: the UAV's outline found inside the box this frame (``range_from = extent``), else None
    extent: tuple[float, float, float, float] | None = None
    range_w_px: float = float("nan")  # the width the range was read from (px): the outline's, else the box's

    @property
    def u_px(self) -> float:
        return 0.5 * (self.box[0] + self.box[2])

    @property
    def v_px(self) -> float:
        return 0.5 * (self.box[1] + self.box[3])

    @property
    def w_px(self) -> float:
        return self.box[2] - self.box[0]

    @property
    def h_px(self) -> float:
        return self.box[3] - self.box[1]


@dataclass
class NeighboursResult:
    frame: int
    t_s: float
    width: int = 0
    height: int = 0
    detections: Detections = field(default_factory=Detections)
    #: boxes of a model's other classes (birds, aircraft: its ``names`` beyond ``uav_classes``),
    #: which are not UAVs and never reach the tracker; drawn as "not a UAV"
    not_uav: Detections = field(default_factory=Detections)
    class_names: list[str] | None = None  # the model's class names (labels of the not_uav boxes)
    dropped_boxes: int = 0  # detector boxes this frame that no frame can hold (non-finite, far off-image)
    tiles: int = 0  # tiles the frame was detected in besides the whole frame (``tile_scale``), 0 = one pass
    det_track_ids: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))  # per detection, 0 = none
    tracks: list[NeighbourTrack] = field(default_factory=list)
    #: tracks in view that the verifier holds back (their P(UAV), verify_stat, under ``verify``): box, P(UAV)
    rejected: list[tuple[tuple[float, float, float, float], float]] = field(default_factory=list)
    follower: FollowerCommand | None = None
    object_width_m: float = 0.0
    confidence: float = 0.0  # the ``confidence`` threshold of this frame (detections may go lower: low_confidence)
    tracker: str = ""
    model: str = ""
    timings_ms: dict[str, float] = field(default_factory=dict)
    note: str = ""
    intermediates: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return any(t.seen for t in self.tracks)

    @property
    def seen_tracks(self) -> list[NeighbourTrack]:
        return [t for t in self.tracks if t.seen]


# a few loaded models, so that re-creating the pipeline (GUI, parameter changes) does not reload
_CACHE: OrderedDict[tuple, Detector] = OrderedDict()
_CACHE_SIZE = 4


def load_detector(path: str, threads: int, input_size: int) -> Detector:
    return _cached(Detector, path, threads, input_size=input_size)


def load_verifier(path: str, threads: int) -> Verifier:
    return _cached(Verifier, path, threads)


def _cached(kind, path: str, threads: int, **kw):
    try:
        st = os.stat(path)
        key = (kind.__name__, os.path.abspath(path), st.st_mtime_ns, st.st_size, int(threads), *kw.values())
    except OSError:
        raise InputError(f"{path}: model file not found") from None
    det = _CACHE.get(key)
    if det is None:
        det = kind(path, threads=threads, **kw)
        _CACHE[key] = det
        while len(_CACHE) > _CACHE_SIZE:
            _CACHE.popitem(last=False)
    else:
        _CACHE.move_to_end(key)
    return det


@register
class Neighbours(Pipeline):
    name = "neighbours"
    title = (
        "Neighbour UAVs: YOLO ONNX detector, track filter, relative 3D position, leader-follower (CTU Prague thesis)"
    )
    PARAMS = PARAMS

    def __init__(self, params: dict[str, Any] | None = None, context=None):
        super().__init__(params, context)
        self._classes = parse_classes(self.params["classes"])
        self.detector: Detector | None = None
        self.verifier: Verifier | None = None
        self._injected: Callable | None = None
        self._load()
        self._load_verifier()

    # -- setup -----------------------------------------------------------------------------------------
    def _load(self) -> None:
        p = self.params
        path = p.get("model")
        if path:
            self.detector = load_detector(path, int(p["threads"]), int(p["input_size"]))
            self.detector.check_classes(self._classes)
            self._injected = None
        else:
            # the app supplies its default model as ``model`` (uavtune.session.DEFAULT_FILES): the
            # pipeline itself knows no file paths
            inj = (self.context.extra or {}).get("detector")
            if inj is None:
                raise InputError(NO_MODEL)
            self.detector = None
            self._injected = inj

    def _load_verifier(self) -> None:
        """The verifier, when ``verify`` > 0 (loaded at first need, then kept)."""
        p = self.params
        if float(p["verify"]) <= 0:
            return
        path = p.get("verifier")
        if not path and self._injected is not None:
            return  # an injected detector's boxes may carry their P(UAV) (Detections.verify)
        if not path:
            raise InputError(f"verify = {float(p['verify']):g} needs a verifier: pass --set verifier=F.onnx")
        self.verifier = load_verifier(path, 1)  # one thread: see Verifier

    def set_params(self, values: dict[str, Any]) -> bool:
        values = self.paramset.validate(values)
        if "classes" in values:
            parse_classes(values["classes"])
        old = dict(self.params)
        was_reset = super().set_params(values)
        self._classes = parse_classes(self.params["classes"])
        if any(old.get(k) != self.params.get(k) for k in ("model", "threads", "input_size")):
            try:
                self._load()
            except InputError:
                self.params.update({k: old[k] for k in ("model", "threads", "input_size")})
                self._load()
                raise
        elif self.detector is not None:
            self.detector.check_classes(self._classes)
        if any(old.get(k) != self.params.get(k) for k in ("verifier", "verify")):
            self.verifier = None
            try:
                self._load_verifier()
            except InputError:
                self.params.update({k: old[k] for k in ("verifier", "verify")})
                self._load_verifier()
                raise
        self._configure_follower()
        return was_reset

    def _configure_follower(self) -> None:
        p = self.params
        f = self.follower
        f.sigma_x, f.sigma_y = float(p["follow_sigma_x"]), float(p["follow_sigma_y"])
        f.speed_mps, f.period_s = float(p["follow_speed_mps"]), float(p["follow_period_s"])
        f.camera_yaw_deg = float(p["camera_yaw_deg"])

    def reset(self) -> None:
        p = self.params
        self._extent = ExtentMemory()
        self.tracker = make_tracker(
            p["tracker"],
            max_uavs=int(p["max_uavs"]),
            gate_px=float(p["gate_px"]),
            lost_timeout_s=float(p["lost_timeout_s"]),
            min_hits=int(p["min_hits"]),
            confirm_window=int(p["confirm_window"]),
            track_confidence=float(p["track_confidence"]),
            verify=float(p["verify"]),
            verify_stat=p["verify_stat"],
            verify_hold=float(p["verify_hold"]),
            verify_hold_after=int(p["verify_hold_after"]),
            high=float(p["confidence"]),
            low=float(p["low_confidence"]),
        )
        self.follower = Follower()
        self._configure_follower()

    def _camera(self, w: int, h: int) -> CameraModel:
        cam = self.context.camera or CameraModel.default_for(w, h)
        return cam.for_size(w, h)

    # -- the step ----------------------------------------------------------------------------------------
    def step(self, frame: Frame) -> NeighboursResult:
        p = self.params
        tm = StageTimer()
        img = frame.image
        H, W = img.shape[:2]
        res = NeighboursResult(
            frame=frame.index,
            t_s=frame.t,
            width=W,
            height=H,
            object_width_m=float(p["object_width_m"]),
            confidence=float(p["confidence"]),
            tracker=p["tracker"],
        )
        kalman = p["tracker"] == "kalman"
        if kalman:  # the thresholds may have changed without a reset
            self.tracker.high, self.tracker.low = float(p["confidence"]), float(p["low_confidence"])
        thr = min(float(p["confidence"]), float(p["low_confidence"])) if kalman else float(p["confidence"])
        if self.detector is not None:
            tile_scale = float(p["tile_scale"])
            res.tiles = len(self.detector.tiles(W, H, tile_scale))
            res.model = self.detector.describe()
            res.class_names = self.detector.names
            if self._classes is None and self.detector.uav_classes is not None:
                det, res.not_uav = self.detector.detect_uavs(
                    img, confidence=thr, nms_iou=float(p["nms_iou"]), tile_scale=tile_scale, timer=tm
                )
            else:
                det = self.detector.detect(
                    img,
                    confidence=thr,
                    classes=self._classes,
                    nms_iou=float(p["nms_iou"]),
                    tile_scale=tile_scale,
                    timer=tm,
                )
        else:
            res.model = "injected detector (no model)"
            det = self._injected(img)
            if self._classes is not None and len(det):
                det = det.subset(np.isin(det.classes, self._classes))
            if len(det):
                det = det.subset(det.scores >= thr)
            tm.lap("inference")
        det, res.dropped_boxes = det.plausible(W, H)
        res.detections = det

        # the verifier looks only at the boxes that join a track (the tracker asks for them once
        # per frame); boxes carrying their P(UAV) already (an injected detector's) are taken as given
        verify = float(p["verify"]) > 0
        source = None
        if verify and det.verify is not None:
            source = det.verify
        elif verify and self.verifier is not None and len(det):
            det.verify = np.full(len(det), np.nan)

            def source(idx: np.ndarray) -> np.ndarray:
                tm.lap("tracking")
                det.verify[idx] = self.verifier.score(img, det.boxes[idx])
                tm.lap("verify")
                return det.verify[idx]

        self.tracker.verify = float(p["verify"])  # may have changed without a reset
        self.tracker.verify_stat = p["verify_stat"]
        self.tracker.verify_hold, self.tracker.verify_hold_after = float(p["verify_hold"]), int(p["verify_hold_after"])
        tracks = self.tracker.update(det.boxes, det.scores, frame.t, verify=source)
        ids = np.zeros(len(det), np.int64)
        for tr in tracks:
            if tr.seen and tr.det_index >= 0:
                ids[tr.det_index] = tr.track_id
        res.det_track_ids = ids
        if verify:
            stat = p["verify_stat"]
            res.rejected = [
                (tuple(float(x) for x in tr.box), float(tr.verify_level(stat))) for tr in self.tracker.rejected()
            ]
        tm.lap("tracking")

        cam = self._camera(W, H)
        L = float(p["object_width_m"])
        fit = p["range_from"] == "extent"
        if fit:
            self._extent.keep(tr.track_id for tr in tracks)
        for tr in tracks:
            b = tuple(float(x) for x in tr.box)
            ext, plain = outline(img, b, float(p["extent_contrast"])) if fit and tr.seen else (None, False)
            u, v, w = 0.5 * (b[0] + b[2]), 0.5 * (b[1] + b[3]), b[2] - b[0]
            if ext is not None:  # the outline's centre is the UAV's direction too
                u, v = 0.5 * (ext[0] + ext[2]), 0.5 * (ext[1] + ext[3])
            if fit:
                w = self._extent.width(tr.track_id, b, ext, bool(tr.seen), plain)[0]
            rp = relative_position(
                cam, u, v, max(w, 1e-3), L, camera_yaw_deg=float(p["camera_yaw_deg"]), ranging=p["ranging"]
            )
            pu = float(tr.verify_level(p["verify_stat"])) if tr.verify_n else float("nan")
            res.tracks.append(
                NeighbourTrack(
                    tr.track_id,
                    b,
                    float(tr.score),
                    bool(tr.seen),
                    int(tr.hits),
                    float(frame.t - tr.first_t),
                    tuple(float(x) for x in rp.xyz_m),
                    rp.range_m,
                    rp.bearing_deg,
                    rp.elevation_deg,
                    pu,
                    self.tracker.held_only(tr),
                    ext,
                    float(w),
                )
            )
        tm.lap("localisation")

        if p["follow"]:
            seen = [t for t in res.tracks if t.seen]
            want = int(p["leader"])
            lead = next((t for t in seen if t.track_id == want), None) if want else (seen[0] if seen else None)
            if lead is not None:
                xt, yt = image_offset(lead.u_px, lead.v_px, cam.cx, cam.cy, W, H)
                res.follower = self.follower.update(frame.t, lead.track_id, xt, yt)
        tm.lap("follow")

        n_seen = len(res.seen_tracks)
        notes = [f"{len(det)} detections, {n_seen} UAV(s) in view"]
        if res.tiles:
            notes.append(f"detected in {res.tiles} tiles and the whole frame")
        if res.rejected:
            levels = ", ".join(f"{pu:.2f}" for _, pu in sorted(res.rejected, key=lambda r: -r[1])[:3])
            more = ", ..." if len(res.rejected) > 3 else ""
            notes.append(
                f"{len(res.rejected)} track(s) the verifier holds back (not a UAV: P(UAV) {levels}{more} "
                f"under verify {float(p['verify']):.2f})"
            )
        if self.tracker.ignored:
            notes.append(f"{self.tracker.ignored} box(es) ignored: max_uavs reached")
        res.note = "; ".join(notes)
        res.timings_ms = tm.ms
        return res
