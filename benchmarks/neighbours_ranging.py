"""Ranging of the ``neighbours`` benchmark (its section 2) and the generated scenes it shares:
the range and direction errors on generated formation scenes with exact truth, from the truth
boxes, from detectors' boxes, and from boxes as loose as the real clips' labels, read from the box
and from the UAV's outline inside it (uavtune.pipelines.neighbours.extent). See
uavtune.benchmarks.neighbours_bench, which runs and prints it.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from uavtune.pipelines.base import Context
from uavtune.pipelines.neighbours import Detections, Neighbours
from uavtune.pipelines.neighbours.detector import Detector, iou_matrix
from uavtune.pipelines.neighbours.extent import object_extent
from uavtune.pipelines.neighbours.geometry import relative_position
from uavtune.synth.formation import FormationRenderer, FormationScene, FormationSpec, truth_rows

UAV_LIKE = [4, 14, 33]  # COCO aeroplane, bird, kite


def med(v):
    return float(np.median(v)) if len(v) else float("nan")


def pct(v, q):
    return float(np.percentile(v, q)) if len(v) else float("nan")


# -- scenes -------------------------------------------------------------------------------------------
def formation_scenes(n_frames: int, seed0: int) -> dict[str, FormationSpec]:
    """The four generated scenes the neighbours benchmarks share (their seeds ``seed0`` + 1..4): UAVs
    against the sky, crossing the horizon, over terrain, and far; 640x480 with barrel distortion."""
    base = FormationSpec(width=640, height=480, fps=30.0, n_frames=n_frames, dist=(-0.08, 0.01, 0.0, 0.0, 0.0))
    r = dataclasses.replace
    return {
        "sky 4-15 m": r(
            base, background="sky", pitch_deg=-8.0, above_m=(0.5, 3.0), range_m=(4.0, 15.0), n_drones=4, seed=seed0 + 1
        ),
        "horizon crossing 5-22 m": r(
            base,
            background="mixed",
            pitch_deg=4.0,
            above_m=(-2.0, 2.0),
            range_m=(5.0, 22.0),
            n_drones=4,
            pattern="crossing",
            seed=seed0 + 2,
        ),
        "terrain 6-25 m": r(
            base,
            background="terrain",
            pitch_deg=12.0,
            above_m=(-8.0, -3.0),
            range_m=(6.0, 25.0),
            n_drones=4,
            seed=seed0 + 3,
        ),
        "far 15-40 m": r(
            base,
            background="mixed",
            pitch_deg=0.0,
            above_m=(-3.0, 3.0),
            range_m=(15.0, 40.0),
            n_drones=5,
            seed=seed0 + 4,
        ),
    }


def scenes(quick: bool) -> dict[str, FormationSpec]:
    s = formation_scenes(45 if quick else 90, 20)
    s["crossing x6 5-20 m"] = dataclasses.replace(
        s["horizon crossing 5-22 m"], pitch_deg=3.0, above_m=(-1.5, 1.5), range_m=(5.0, 20.0), n_drones=6, seed=25
    )
    if quick:
        s = {k: s[k] for k in ("sky 4-15 m", "horizon crossing 5-22 m", "far 15-40 m")}
    return s


def usable(row) -> bool:
    return row["x1"] is not None and bool(row["in_frame"]) and row["occluded"] <= 0.0


def direction_error_deg(est, row) -> float:
    t = np.array([row["x_m"], row["y_m"], row["z_m"]])
    c = float(est @ t / np.linalg.norm(est) / np.linalg.norm(t))
    return math.degrees(math.acos(min(1.0, max(-1.0, c))))


# -- 2. ranging -----------------------------------------------------------------------------------------
def calibrated_width(spec: FormationSpec) -> float:
    """The median apparent width of the scenes' airframe over random poses, from a separate
    calibration scene (another seed): the L a user would measure for this airframe."""
    cal = dataclasses.replace(spec, seed=9999, n_drones=8, n_frames=60, pattern="formation")
    sc = FormationScene(cal)
    w = [row["width_m"] for i in range(0, cal.n_frames, 2) for row in truth_rows(sc, i) if usable(row)]
    return float(np.median(w))


WIDTHS = ("true width", "nominal width", "calibrated width")
#: the two airframes of section 2 (FormationSpec.guard)
AIRFRAMES = {"round (guard ring, the thesis' premise)": "ring", "open X / + frame": "none"}


def ranging_truth(specs: dict[str, FormationSpec], L_cal: float) -> dict:
    res = {}
    for sname, spec in specs.items():
        sc = FormationScene(spec)
        cam = sc.camera
        acc = {}
        for i in range(spec.n_frames):
            for row in truth_rows(sc, i):
                if not usable(row):
                    continue
                for method in ("seed", "angular"):
                    for wname, L in (
                        ("true width", row["width_m"]),
                        ("nominal width", spec.object_width_m),
                        ("calibrated width", L_cal),
                    ):
                        rp = relative_position(cam, row["u_px"], row["v_px"], row["w_px"], L, ranging=method)
                        a = acc.setdefault((method, wname), {"range": [], "dir": []})
                        a["range"].append(abs(rp.range_m / row["range_m"] - 1) * 100)
                        a["dir"].append(direction_error_deg(rp.xyz_m, row))
        res[sname] = acc
    return res


def render_and_detect(specs, detectors: dict[str, tuple[Detector, list | None]]):
    """Per scene: truth rows per frame and each detector's detections (its classes, conf 0.1)."""
    out = {}
    for sname, spec in specs.items():
        r = FormationRenderer(spec)
        frames = []
        for i in range(spec.n_frames):
            fr, rows = r.frame(i)
            dets = {
                m: d.detect(fr.image, confidence=0.1, classes=cls, nms_iou=0.45) for m, (d, cls) in detectors.items()
            }
            # the UAV's outline inside each box (range_from = extent), for the boxes ranged below
            for det in dets.values():
                det.extents = [
                    object_extent(fr.image, b) if sc >= 0.3 else None for b, sc in zip(det.boxes, det.scores)
                ]
            frames.append((rows, dets))
        out[sname] = (spec, r.camera, frames)
    return out


def match_boxes(a_boxes, b_boxes, thr=0.3):
    """Hungarian matches (i, j) between two box lists with IoU >= thr."""
    if not len(a_boxes) or not len(b_boxes):
        return []
    from scipy.optimize import linear_sum_assignment

    iou = iou_matrix(np.asarray(a_boxes), np.asarray(b_boxes))
    r, c = linear_sum_assignment(-iou)
    return [(int(i), int(j)) for i, j in zip(r, c) if iou[i, j] >= thr]


def ranging_detections(rendered, L: float, conf: float = 0.3) -> dict:
    res = {}
    for _spec, cam, frames in rendered.values():
        for m in frames[0][1]:
            a = res.setdefault(
                m, {"range": [], "signed": [], "dir": [], "truth": 0, "hit": 0, "det": 0, "outline": [], "found": 0}
            )
            for rows, dets in frames:
                keep = dets[m].scores >= conf
                extents = [e for e, k in zip(dets[m].extents, keep) if k]
                d = dets[m].subset(keep)
                good = [q for q in rows if usable(q)]
                tb = [[q["x1"], q["y1"], q["x2"], q["y2"]] for q in good]
                a["truth"] += len(good)
                a["det"] += len(d)
                for i, j in match_boxes(tb, d.boxes):
                    q, b = good[i], d.boxes[j]
                    a["hit"] += 1
                    rp = relative_position(cam, (b[0] + b[2]) / 2, (b[1] + b[3]) / 2, b[2] - b[0], L)
                    a["range"].append(abs(rp.range_m / q["range_m"] - 1) * 100)
                    a["signed"].append((rp.range_m / q["range_m"] - 1) * 100)
                    a["dir"].append(direction_error_deg(rp.xyz_m, q))
                    e = extents[j]  # read from the outline where one is found, else the box
                    if e is not None:
                        a["found"] += 1
                        rp = relative_position(cam, (e[0] + e[2]) / 2, (e[1] + e[3]) / 2, e[2] - e[0], L)
                    a["outline"].append(abs(rp.range_m / q["range_m"] - 1) * 100)
    return res


def _loose_box(q, rng) -> tuple[float, float, float, float]:
    """A box drawn as loosely as the real clips' labels around truth row ``q``: at least 26-32 x 21-26
    px, 1.1-1.5 times a larger UAV, off centre by up to a tenth of the box."""
    k = rng.uniform(1.1, 1.5)
    w, h = max(k * q["w_px"], rng.uniform(26, 32)), max(k * q["h_px"], rng.uniform(21, 26))
    cx, cy = q["u_px"] + rng.uniform(-0.1, 0.1) * w, q["v_px"] + rng.uniform(-0.1, 0.1) * h
    return cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2


def ranging_loose(specs: dict[str, FormationSpec], L: float, seed: int = 7) -> dict:
    """Range errors from loose boxes (:func:`_loose_box`, seeded) per scene: read from the box and
    from the UAV's outline inside it (where none is found, the box), box by box; and through the
    pipeline fed those boxes (its tracks, ``range_from`` box and extent: a frame without an outline
    reads the track's remembered ratio), its tracks matched to the nearest truth."""
    out = {}
    for sname, spec in specs.items():
        r = FormationRenderer(spec)
        acc = out.setdefault(sname, {"box": [], "outline": [], "found": 0, "track box": [], "track outline": []})
        frames = [r.frame(i) for i in range(spec.n_frames)]
        rng = np.random.default_rng(seed)
        loose = [[(q, _loose_box(q, rng)) for q in rows if usable(q)] for _, rows in frames]
        for (fr, _), boxes in zip(frames[::2], loose[::2]):
            for q, b in boxes:
                cx, cy, w = (b[0] + b[2]) / 2, (b[1] + b[3]) / 2, b[2] - b[0]
                acc["box"].append(abs(relative_position(r.camera, cx, cy, w, L).range_m / q["range_m"] - 1) * 100)
                e = object_extent(fr.image, b)
                if e is not None:
                    acc["found"] += 1
                    cx, cy, w = (e[0] + e[2]) / 2, (e[1] + e[3]) / 2, e[2] - e[0]
                acc["outline"].append(abs(relative_position(r.camera, cx, cy, w, L).range_m / q["range_m"] - 1) * 100)
        for mode in ("box", "extent"):
            cur = {}

            def det(_img, cur=cur):
                b = np.array([bx for _, bx in cur["boxes"]]).reshape(-1, 4)
                return Detections(b, np.full(len(b), 0.9), np.zeros(len(b), np.int64))

            p = Neighbours(
                {"object_width_m": L, "range_from": mode, "follow": False},
                Context(camera=r.camera, extra={"detector": det}),
            )
            key = "track outline" if mode == "extent" else "track box"
            for (fr, _), boxes in zip(frames, loose):
                cur["boxes"] = boxes
                res = p.step(fr)
                for t in res.seen_tracks:
                    if boxes:
                        q = min((q for q, _ in boxes), key=lambda q: math.hypot(q["u_px"] - t.u_px, q["v_px"] - t.v_px))
                        acc[key].append(abs(t.range_m / q["range_m"] - 1) * 100)
    return out


def ranging_tracks(specs: dict[str, FormationSpec], L: float, params: dict) -> dict:
    """Range errors of the pipeline's tracks (``params``: a detector and its settings, as the app
    runs them) per scene, read from the box and from the UAV's outline (``range_from``), each
    track matched to the truth box it overlaps most (IoU >= 0.3)."""
    out = {}
    for sname, spec in specs.items():
        r = FormationRenderer(spec)
        frames = [r.frame(i) for i in range(spec.n_frames)]
        acc = out.setdefault(sname, {})
        for mode in ("box", "extent"):
            p = Neighbours(dict(params, object_width_m=L, range_from=mode), Context(camera=r.camera))
            e = acc.setdefault(mode, [])
            for fr, rows in frames:
                res = p.step(fr)
                good = [q for q in rows if usable(q)]
                if not good or not res.seen_tracks:
                    continue
                iou = iou_matrix(
                    np.array([[q["x1"], q["y1"], q["x2"], q["y2"]] for q in good]),
                    np.array([t.box for t in res.seen_tracks]),
                )
                for j, t in enumerate(res.seen_tracks):
                    i = int(np.argmax(iou[:, j]))
                    if iou[i, j] >= 0.3:
                        e.append(abs(t.range_m / good[i]["range_m"] - 1) * 100)
    return out
