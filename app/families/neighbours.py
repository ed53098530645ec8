"""The neighbours family: overlay, CSV rows, Rerun logging and readouts of a
:class:`~uavtune.pipelines.neighbours.NeighboursResult` (nothing here computes).

``draw_neighbours(image_bgr, result, style=None) -> image_bgr`` draws *in place* and returns the
image (:func:`uavtune.families.render` hands it a copy):

* every UAV in view: a box in its track's colour, labelled ``#id conf range`` (e.g. ``#2 0.81 14.3 m``),
  with the verifier's P(UAV) over the track when it runs (``UAV 97%``: its mean or median,
  ``verify_stat``), and ``held`` when the verifier's hold reports it under ``verify``
  (``UAV 71% held``); the leader is marked ``L``;
* a UAV held after a miss (until ``lost_timeout_s``): a dashed, dimmed box labelled ``#id lost``;
* detections no track took (below the threshold of a new track, beyond ``max_uavs``, merged
  duplicates): thin grey boxes with their score, when ``style.weak`` (off by default);
* boxes of a model's other classes (a bird, an aircraft: the project's own detector has them),
  which never reach the tracker: thin blue dashed boxes labelled ``bird 0.74`` (at or above
  ``confidence``); tracks the verifier holds back (their P(UAV), mean or median, under ``verify``)
  alike, labelled ``not a UAV 0.12`` (that P(UAV));
* the leader-follower command (§5.2 of the CTU Prague bachelor thesis "Implementation of a computer
  vision algorithm for onboard detection of unmanned aircraft"): an arrow from the principal point
  along the image-plane command (right, down), its length the thrust gain m times a quarter of the
  image height, and a readout of m, the body-frame velocity and the setpoint;
* a HUD line: UAVs in view, detections, tracker, note.

CSV columns ``frame,t_s,track_id,x_m,y_m,z_m,range_m,confidence,u_px,v_px,w_px,h_px,range_w_px``,
one row per UAV seen in the frame: ``u_px, v_px`` the box centre and ``w_px, h_px`` its size in
frame pixels; ``x_m, y_m, z_m`` the position in the observer's body frame (X forward, Y left, Z up),
``range_m`` the distance from the camera and ``range_w_px`` the width it was read from (the UAV's
outline inside the box, ``range_from = extent``, else the box's width). Tracks held after a miss
are not written: a row is an observation of that frame, and a frame without a UAV writes no row.

Tuning (``uavtune tune``): the tracks seen in a frame are matched to its truth boxes (a generated
formation flight's ``truth.csv`` or a drone video's labels, uavtune.io.labels.read_box_truth) by
the centre rule of uavtune.pipelines.neighbours.matching; the objective is 100 - F1 pooled over
the frames, with the recall and the precision beside it.
"""

from __future__ import annotations

import math
from typing import Any

import cv2
import numpy as np

from uavtune.families.base import Family
from uavtune.io.csvnum import num as _num
from uavtune.io.labels import read_box_truth
from uavtune.pipelines.neighbours.matching import match_counts
from uavtune.record.columns import FrameContext, _rr
from uavtune.record.entities import (
    CLASS_DETECTION,
    CLASS_NOT_UAV,
    CLASS_TRACK,
    CLASS_WEAK,
    E_DETECTIONS,
    E_NEIGHBOURS,
    E_NOT_UAV,
    E_WEAK,
)

PALETTE = [
    (60, 200, 60),
    (235, 110, 20),
    (40, 40, 235),
    (0, 200, 240),
    (200, 60, 200),
    (230, 220, 0),
    (0, 140, 255),
    (150, 255, 150),
    (255, 150, 150),
    (120, 120, 255),
]
GREY = (170, 170, 170)
WHITE = (255, 255, 255)
BLACK = (0, 0, 0)


def track_colour(track_id: int) -> tuple[int, int, int]:
    return PALETTE[(int(track_id) - 1) % len(PALETTE)]


def _scale(img: np.ndarray) -> float:
    return max(0.4, img.shape[0] / 1100.0)


def _text(img, text, org, color=WHITE, scale=None, alpha=0.55) -> tuple[int, int]:
    """Text on a translucent dark box, top-left at ``org`` (clamped into the image). Returns the
    box size."""
    s, th, (w, h), base, pad = _text_metrics(img, text, scale)
    H, W = img.shape[:2]
    x = int(min(max(0, org[0]), max(0, W - w - 2 * pad)))
    y = int(min(max(0, org[1]), max(0, H - h - base - 2 * pad)))
    x1, y1 = min(W, x + w + 2 * pad), min(H, y + h + base + 2 * pad)
    if x1 > x and y1 > y:
        roi = img[y:y1, x:x1]
        roi[:] = (roi.astype(np.float32) * (1 - alpha)).astype(np.uint8)
    cv2.putText(img, text, (x + pad, y + pad + h), cv2.FONT_HERSHEY_SIMPLEX, s, color, th, cv2.LINE_AA)
    return w + 2 * pad, h + base + 2 * pad


def _text_metrics(img, text, scale=None):
    """Font scale, stroke, text size, baseline and padding of :func:`_text`'s box for ``text``."""
    s = _scale(img) if scale is None else scale
    th = max(1, int(round(s * 2)))
    (w, h), base = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, s, th)
    return s, th, (w, h), base, max(2, int(h * 0.3))


def _label(img, placed, text, org, color, scale=None, alpha=0.55) -> None:
    """:func:`_text` at ``org``, or moved down until it covers none of the ``placed`` labels
    (:func:`free_spot`, which then holds this one too)."""
    _, _, (w, h), base, pad = _text_metrics(img, text, scale)
    w, h = w + 2 * pad, h + base + 2 * pad
    H, W = img.shape[:2]
    x = int(min(max(0, org[0]), max(0, W - w)))
    _text(img, text, (x, free_spot(placed, x, max(0, int(org[1])), w, h, H)), color, scale, alpha)


def free_spot(placed: list[tuple[int, int, int, int]], x: int, y: int, w: int, h: int, limit: int) -> int:
    """The top of a ``w`` x ``h`` label at ``x``: ``y``, or the first place below it (a label's
    height at a time, no lower than ``limit``) where it covers no label in ``placed``, which gets
    it. Neighbouring boxes (an aeroplane boxed twice, a drone beside a twig) then keep legible labels."""
    for _ in range(8):
        if y + h > limit or not any(
            x < px + pw and px < x + w and y < py + ph and py < y + h for px, py, pw, ph in placed
        ):
            break
        y += h + 1
    placed.append((x, y, w, h))
    return y


def _dashed_rect(img, p0, p1, color, th, dash=6) -> None:
    x0, y0 = p0
    x1, y1 = p1
    for (ax, ay), (bx, by) in (((x0, y0), (x1, y0)), ((x1, y0), (x1, y1)), ((x1, y1), (x0, y1)), ((x0, y1), (x0, y0))):
        L = math.hypot(bx - ax, by - ay)
        n = max(1, int(L // (2 * dash)))
        for k in range(n + 1):
            t0, t1 = (2 * k * dash) / max(L, 1), min(1.0, (2 * k + 1) * dash / max(L, 1))
            if t0 >= 1:
                break
            cv2.line(
                img,
                (int(ax + (bx - ax) * t0), int(ay + (by - ay) * t0)),
                (int(ax + (bx - ax) * t1), int(ay + (by - ay) * t1)),
                color,
                th,
                cv2.LINE_AA,
            )


def _pt(x: float, y: float) -> tuple[int, int]:
    return int(round(x)), int(round(y))


def draw_neighbours(image_bgr: np.ndarray, result: Any, style: Any = None) -> np.ndarray:
    img = image_bgr
    if img.ndim == 2:
        img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    H, W = img.shape[:2]
    th = max(1, int(round(W / 640)))
    hud = getattr(style, "hud", True) if style is not None else True

    det = getattr(result, "detections", None)
    ids = np.asarray(getattr(result, "det_track_ids", []), np.int64)
    # off by default: with the second association stage every box down to low_confidence (0.1)
    # comes back, and on textured ground they bury the tracks (the GUI's Display folder turns them on)
    weak = getattr(style, "weak", False) if style is not None else False
    placed: list[tuple[int, int, int, int]] = []  # the labels drawn so far (x, y, w, h)
    if weak and det is not None and len(det):
        for i, (b, s) in enumerate(zip(det.boxes, det.scores)):
            if i < len(ids) and ids[i] > 0:
                continue
            cv2.rectangle(img, _pt(b[0], b[1]), _pt(b[2], b[3]), GREY, 1, cv2.LINE_AA)
            _label(img, placed, f"{s:.2f}", (b[0], b[3] + 2), GREY, scale=_scale(img) * 0.8, alpha=0.3)

    for name, b, sc in not_uav_boxes(result):
        _dashed_rect(img, _pt(b[0], b[1]), _pt(b[2], b[3]), NOT_UAV_BGR, th)
        _label(img, placed, f"{name} {sc:.2f}", (b[0], b[3] + 2), NOT_UAV_BGR, scale=_scale(img) * 0.8)

    fol = getattr(result, "follower", None)
    leader = fol.leader_id if fol is not None else None
    for tr in getattr(result, "tracks", []):
        c = track_colour(tr.track_id)
        x0, y0, x1, y1 = tr.box
        if tr.seen:
            cv2.rectangle(img, _pt(x0, y0), _pt(x1, y1), c, th + 1, cv2.LINE_AA)
            ext = getattr(tr, "extent", None)
            if ext is not None:  # the outline the range is read from: a thin frame inside the box
                cv2.rectangle(img, _pt(ext[0], ext[1]), _pt(ext[2], ext[3]), c, 1, cv2.LINE_AA)
            label = f"#{tr.track_id} {tr.confidence:.2f} {tr.range_m:.1f} m"
            pu = getattr(tr, "p_uav", float("nan"))
            label += f" UAV {pu:.0%}" if math.isfinite(pu) else ""
            label += " held" if getattr(tr, "held", False) else ""
            if leader == tr.track_id:
                label = "L " + label
        else:
            dim = tuple(int(v * 0.6) for v in c)
            _dashed_rect(img, _pt(x0, y0), _pt(x1, y1), dim, th)
            label = f"#{tr.track_id} lost"
        _, _, (_, h), base, pad = _text_metrics(img, label)
        ty = int(y0) - h - base - 2 * pad - 2
        if ty < 2.5 * (h + base + 2 * pad) and hud:  # under the HUD line: put the label below the box
            ty = int(y1) + 3
        _label(img, placed, label, (x0, ty), c if tr.seen else GREY)

    if fol is not None:
        cx, cy = W / 2.0, H / 2.0
        vh, vv = fol.image_velocity
        n = math.hypot(vh, vv)
        L = fol.gain * 0.25 * H
        cv2.circle(img, _pt(cx, cy), 3 * th + 1, WHITE, -1, cv2.LINE_AA)
        if n > 0 and L >= 2:
            tip = _pt(cx + vh / n * L, cy + vv / n * L)
            cv2.arrowedLine(img, _pt(cx, cy), tip, BLACK, 3 * th + 2, cv2.LINE_AA, tipLength=0.25)
            cv2.arrowedLine(img, _pt(cx, cy), tip, WHITE, 2 * th, cv2.LINE_AA, tipLength=0.25)
        v = fol.velocity_mps
        sp = fol.setpoint_m
        _text(
            img,
            f"leader #{fol.leader_id}  m={fol.gain:.2f}  v=({v[0]:+.2f},{v[1]:+.2f},{v[2]:+.2f}) m/s  "
            f"setpoint=({sp[0]:+.1f},{sp[1]:+.1f},{sp[2]:+.1f}) m",
            (int(W * 0.01), H),
        )
    if hud:
        seen = sum(1 for t in getattr(result, "tracks", []) if t.seen)
        dets = detections_text(det, float(getattr(result, "confidence", 0.0) or 0.0))
        n_not = len(not_uav_boxes(result))
        dets += f", {n_not} not a UAV" if n_not else ""
        line = f"frame {getattr(result, 'frame', '?')}: {seen} UAV(s) in view, {dets}, {getattr(result, 'tracker', '')}"
        label = getattr(style, "label", "") if style is not None else ""
        _text(img, (f"{label}: " if label else "") + line, (int(W * 0.01), int(H * 0.012)))
    return img


#: the "not a UAV" boxes (a model's bird / aircraft classes), BGR
NOT_UAV_BGR = (255, 160, 120)


def not_uav_boxes(result) -> list[tuple[str, np.ndarray, float]]:
    """(class name, box, score) of the frame's boxes of the model's other classes at or above
    ``confidence``, then ("not a UAV", box, its P(UAV)) of the tracks the verifier holds back."""
    out = []
    nu = getattr(result, "not_uav", None)
    if nu is not None and len(nu):
        names = getattr(result, "class_names", None) or []
        keep = above_confidence(nu, float(getattr(result, "confidence", 0.0) or 0.0))
        for b, sc, c in zip(nu.boxes[keep], nu.scores[keep], nu.classes[keep]):
            out.append((names[int(c)] if 0 <= int(c) < len(names) else f"class {int(c)}", b, float(sc)))
    for b, pu in getattr(result, "rejected", None) or []:
        out.append(("not a UAV", np.asarray(b, float), float(pu)))
    return out


def above_confidence(det, confidence: float) -> np.ndarray:
    """Which of a frame's detections score at least ``confidence`` (the rest are the weak boxes
    the Kalman tracker's second stage also gets, down to low_confidence); all when they carry
    no scores. The HUD counts these, and so does the recording's ``metrics/n_detections``."""
    n_det = len(np.asarray(getattr(det, "boxes", np.zeros((0, 4)))).reshape(-1, 4)) if det is not None else 0
    scores = np.asarray(getattr(det, "scores", [])).reshape(-1)
    return scores >= confidence if len(scores) == n_det else np.ones(n_det, bool)


def detections_text(det, confidence: float) -> str:
    """The HUD's count of a frame's detections: those at or above ``confidence`` apart from the weak
    ones the Kalman tracker's second stage also gets (down to low_confidence), or the HUD would say
    "6 detection(s)" above a frame with one box drawn."""
    n_det = len(det) if det is not None else 0
    n_strong = int(np.count_nonzero(above_confidence(det, confidence)))
    return f"{n_strong} detection(s)" + (f" (+{n_det - n_strong} weak)" if n_det > n_strong else "")


def record(ctx: FrameContext, res) -> None:
    """``neighbours``: detections as Boxes2D (label: the track id when associated, and the
    score; the weak ones, below ``confidence`` and taken by no track, in their own entity), the
    tracks seen in this frame as Points3D in ``world/neighbours`` (the observer's body frame of
    the thesis, X forward, Y left, Z up, under a static rotation into the world axes), labels =
    track ids, and metrics n_detections (at or above ``confidence``) / n_tracks / range_m
    (nearest track)."""
    rr = _rr()
    det = getattr(res, "detections", None)
    boxes = np.asarray(getattr(det, "boxes", np.zeros((0, 4))), np.float32).reshape(-1, 4)
    scores = np.asarray(getattr(det, "scores", np.zeros(0)), np.float32).reshape(-1)
    tid = np.asarray(getattr(res, "det_track_ids", np.zeros(0)), np.int64).reshape(-1)
    if len(tid) != len(boxes):
        tid = np.zeros(len(boxes), np.int64)
    half = (boxes[:, 2:] - boxes[:, :2]) / 2
    has_scores = len(scores) == len(boxes)
    labels = (
        [(f"#{int(i)} " if i > 0 else "") + f"{sc:.2f}" for i, sc in zip(tid, scores)]
        if has_scores
        else [f"#{int(i)}" if i > 0 else "" for i in tid]
    )
    above = above_confidence(det, float(getattr(res, "confidence", 0.0) or 0.0))
    strong = above | (tid > 0)
    cls = np.where(tid > 0, CLASS_TRACK, CLASS_DETECTION).astype(np.uint16)
    s, w = np.flatnonzero(strong), np.flatnonzero(~strong)
    ctx.overlay(
        E_DETECTIONS,
        rr.Boxes2D,
        "half_sizes",
        half_sizes=half[s],
        centers=boxes[s, :2] + half[s],
        labels=[labels[k] for k in s],
        class_ids=cls[s],
    )
    ctx.overlay(
        E_WEAK,
        rr.Boxes2D,
        "half_sizes",
        half_sizes=half[w],
        centers=boxes[w, :2] + half[w],
        labels=[labels[k] for k in w],
        class_ids=np.array([CLASS_WEAK], np.uint16),
    )
    nu = not_uav_boxes(res)
    nb = np.array([b for _, b, _ in nu], np.float32).reshape(-1, 4)
    nh = (nb[:, 2:] - nb[:, :2]) / 2
    ctx.overlay(
        E_NOT_UAV,
        rr.Boxes2D,
        "half_sizes",
        half_sizes=nh,
        centers=nb[:, :2] + nh,
        labels=[f"{n} {sc:.2f}" for n, _, sc in nu],
        class_ids=np.array([CLASS_NOT_UAV], np.uint16),
    )
    seen = [t for t in getattr(res, "tracks", []) if getattr(t, "seen", False)]
    xyz = np.array([t.xyz_m for t in seen], np.float32).reshape(-1, 3)
    ctx.overlay(
        E_NEIGHBOURS,
        rr.Points3D,
        "positions",
        positions=xyz,
        labels=[str(int(t.track_id)) for t in seen],
        class_ids=np.full(len(seen), CLASS_TRACK, np.uint16),
    )
    ctx.add("metrics/n_detections", rr.Scalars, scalars=np.array([float(np.count_nonzero(above))]))
    ctx.add("metrics/n_tracks", rr.Scalars, scalars=np.array([float(len(seen))]))
    if seen:
        ctx.add("metrics/range_m", rr.Scalars, scalars=np.array([float(min(t.range_m for t in seen))]))


def record_views() -> list:
    import rerun.blueprint as rrb

    return [
        rrb.TimeSeriesView(origin="metrics/range_m", name="range (m)"),
        rrb.TimeSeriesView(
            origin="metrics", contents=["$origin/n_detections", "$origin/n_tracks"], name="detections / tracks"
        ),
    ]


NEIGHBOURS_COLUMNS = [
    "frame",
    "t_s",
    "track_id",
    "x_m",
    "y_m",
    "z_m",
    "range_m",
    "confidence",
    "u_px",
    "v_px",
    "w_px",
    "h_px",
    "range_w_px",
]


def neighbours_rows(result: Any) -> list[list[str]]:
    rows = []
    for tr in sorted((t for t in result.tracks if t.seen), key=lambda t: t.track_id):
        x, y, z = tr.xyz_m
        rows.append(
            [
                str(result.frame),
                _num(result.t_s),
                str(int(tr.track_id)),
                _num(x, 4),
                _num(y, 4),
                _num(z, 4),
                _num(tr.range_m, 4),
                _num(tr.confidence, 4),
                _num(tr.u_px, 3),
                _num(tr.v_px, 3),
                _num(tr.w_px, 3),
                _num(tr.h_px, 3),
                _num(getattr(tr, "range_w_px", tr.w_px), 3),
            ]
        )
    return rows


def readouts(res) -> dict[str, object]:
    """The numbers a person tuning this pipeline watches; the detections counted as the HUD
    counts them (at or above ``confidence``, the weaker ones the tracker may still take apart)."""
    seen = [t for t in res.tracks if t.seen]
    near = min(seen, key=lambda t: t.range_m) if seen else None
    det = res.detections
    n_all = len(det.boxes) if hasattr(det, "boxes") else None
    n_above = int(np.count_nonzero(above_confidence(det, float(res.confidence or 0.0)))) if n_all is not None else None
    out: dict[str, object] = {
        "detections (weak)": None if n_all is None else f"{n_above} (+{n_all - n_above})",
        "tracks (seen / kept)": f"{len(seen)} / {len(res.tracks)}",
        # a frame larger than the network input times tile_scale is also detected in tiles
        "detected in": f"{res.tiles} tiles + whole frame" if res.tiles else "one pass",
        "nearest: track": near.track_id if near else None,
        "nearest: range (m)": near.range_m if near else None,
        "nearest: bearing (deg, + left)": near.bearing_deg if near else None,
    }
    if res.follower is not None:
        out["leader"] = res.follower.leader_id
        out["thrust gain m(k)"] = res.follower.gain
    return out


def primary(res) -> tuple[str, float | None]:
    seen = [t.range_m for t in res.tracks if t.seen]
    return "nearest range (m)", (min(seen) if seen else None)


def scene_objects(res) -> list[tuple[int, tuple[float, float, float], float]]:
    return [(int(t.track_id), tuple(float(v) for v in t.xyz_m), float(t.range_m)) for t in res.tracks if t.seen]


def frame_counts(res, truth: dict) -> tuple[int, int, int] | None:
    """The tracks seen in this frame against its truth boxes (``truth_row``: ``{"boxes", "ignore"}``,
    uavtune.io.labels.read_box_truth), by the centre rule of uavtune.pipelines.neighbours.matching:
    (hits, missed truth boxes, false tracks)."""
    if truth is None or "boxes" not in truth:
        return None
    boxes = np.array([t.box for t in getattr(res, "tracks", []) if t.seen], np.float64).reshape(-1, 4)
    return match_counts(boxes, truth["boxes"], truth.get("ignore"))


def frame_error(res, truth: dict) -> float | None:
    """The frame's misses and false tracks in % of its truth boxes (100 when a frame without a
    neighbour shows one): the per-frame figure beside the pooled objective."""
    c = frame_counts(res, truth)
    if c is None:
        return None
    tp, fn, fp = c
    return 100.0 * min(1.0, (fn + fp) / max(tp + fn, 1))


FAMILY = Family(
    name="neighbours",
    prefix="neighbours",
    draw=draw_neighbours,
    csv_columns=tuple(NEIGHBOURS_COLUMNS),
    csv_rows=neighbours_rows,
    record=record,
    record_views=record_views,
    overlay_entities=(E_DETECTIONS, E_WEAK, E_NOT_UAV, E_NEIGHBOURS),
    hidden_entities=(E_WEAK,),
    mount="forward",
    ok_words="with a UAV in view",
    readouts=readouts,
    primary=primary,
    scene_objects=scene_objects,
    frame_error=frame_error,
    frame_counts=frame_counts,
    truth_reader=read_box_truth,
    error_unit="%",
    error_cap=100.0,
)
