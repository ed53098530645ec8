"""Tracked UAVs against the labelled CC0 clips: what a user of the ``neighbours`` pipeline sees.

    python -m uavtune.benchmarks.detector_tracks [--split test|val] [--model F.onnx] [--quick]
        [--mosaic K | --far K] [--json OUT]

Each clip of the split (uavtune.train.splits: by blocks of consecutive clips, every class in every
split) runs through the ``neighbours`` pipeline frame by frame at 30 fps, detector and tracker, at
the app's settings for the model (uavtune.session), and the **reported** UAVs (confirmed tracks
seen in the frame: the rows of the CSV, the boxes the overlay draws) are scored:

* **drone clips**: recall (labelled drones with a reported UAV on them) and precision (reported
  UAVs on a labelled drone). A frame whose label is empty has no drone in view: every UAV
  reported there is a false one. Two matching rules side by side: IoU >= 0.3, and the reported
  box's centre inside the label grown by a fifth of its size on each side, at least 2 px
  (uavtune.pipelines.neighbours.matching, the rule the tuner scores with too). The labels of the
  data set are drawn loosely around small drones (1.5-5x the drone's extent for drones of a few
  pixels), so a correct tight box often has an IoU under 0.3 with them; **the targets use the
  centre rule**.
* **bird, aeroplane and helicopter clips**: false tracked UAVs per frame (every reported UAV is
  one), per class.

With the bundled detector the bundled patch verifier (uavtune.pipelines.neighbours.verifier) runs
beside it, as in the app: every box of every frame gets its P(UAV) once, carried with the box
through the replays (``--verifier F`` another one, ``--no-verifier`` none; the grid then adds the
``verify`` threshold, each with the track's mean and median, ``verify_stat``).

``--mosaic K`` shows the clips of a class K x K side by side in each frame (1920x1536 for K = 3):
footage larger than the detector was trained on, with every UAV at its clip's pixel size, where
the pipeline's ``tile_scale`` matters (``--set tile_scale=0`` for one pass).

``--far K`` shows them K x K, each shrunk to 1/K (area average), in a frame of a clip's size: the
split's drones, birds and aircraft as seen from K times farther, a few pixels across. The clips
hold few far drones (and the validation split almost none), so this is how the far case is
measured on clips no model was trained on.

The detector runs once per frame at a low threshold and its boxes are kept, so the sweep (the
pipeline again at other ``confidence`` values, and the temporal rule's ``min_hits`` /
``confirm_window`` / ``track_confidence``) replays the very same detections through the
pipeline's own thresholds and tracker. YOLOX-nano's class "aeroplane" (COCO 4) runs beside it in
the same run when its file is in the public data folder (``models/yolox_nano``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from uavtune.io.labels import read_drone_labels
from uavtune.pipelines.base import Context, Frame
from uavtune.pipelines.neighbours import Neighbours
from uavtune.pipelines.neighbours.detector import Detections, Detector, iou_matrix
from uavtune.pipelines.neighbours.matching import centre_hits, match_counts
from uavtune.pipelines.neighbours.verifier import Verifier
from uavtune.resources import default_model, default_verifier, public_data_dir
from uavtune.train import splits

DRONES = public_data_dir() / "drones" / "svanstrom"
YOLOX = public_data_dir() / "models" / "yolox_nano" / "yolox_nano.onnx"
#: the lowest threshold the cached detections are kept from (no setting of the sweep goes lower)
FLOOR = 0.05
FPS = 30.0


@dataclass
class Clip:
    name: str
    cls: str
    truth: list[np.ndarray]  # per frame: (0 or 1, 4) box, pixel-centre convention
    dets: list[Detections]  # per frame, scores >= FLOOR
    shape: tuple[int, int]
    objects: list[np.ndarray] | None = None  # a bird / aircraft clip: its labelled object per frame
    #: clips shown side by side in each frame (``--mosaic``, ``--far``): false UAVs per frame are
    #: counted per clip frame, comparable with the clips' own, and the replay lets in max_uavs each
    views: int = 1


def match(boxes: np.ndarray, truth: np.ndarray, rule: str) -> tuple[int, int, int]:
    """(tp, fp, fn) of one frame, each truth box taking at most one box: ``rule`` "centre" is the
    pipeline's matching rule (uavtune.pipelines.neighbours.matching: the centre inside the label
    grown by a fifth of its size, at least 2 px, on each side), "iou" pairs at IoU >= 0.3, best first."""
    n, m = len(boxes), len(truth)
    if not n or not m:
        return 0, n, m
    if rule == "centre":
        tp, fn, fp = match_counts(boxes, truth)
        return tp, fp, fn
    q = iou_matrix(np.asarray(boxes, float), np.asarray(truth, float))
    tp = 0
    used_b, used_t = set(), set()
    for flat in np.argsort(-q, axis=None, kind="stable"):
        i, j = divmod(int(flat), m)
        if q[i, j] < 0.3:
            break
        if i in used_b or j in used_t:
            continue
        used_b.add(i)
        used_t.add(j)
        tp += 1
    return tp, n - tp, m - tp


def _frames(name: str, max_frames: int = 0):
    """(frame, its labelled box: (0 or 1, 4), pixel-centre convention) of one clip, in order."""
    lab = read_drone_labels(DRONES / "labels" / f"{name}.csv")
    cap = cv2.VideoCapture(str(DRONES / "videos" / f"{name}.mp4"))
    i = 0
    try:
        while not max_frames or i < max_frames:
            ok, img = cap.read()
            if not ok:
                return
            b = lab.get(i + 1)  # label i + 1 = decoded frame i
            # labels are in pixel edges, reported boxes in pixel centres
            yield img, (np.asarray([b], float).reshape(-1, 4) - 0.5 if b is not None else np.zeros((0, 4)))
            i += 1
    finally:
        cap.release()


def _detect(
    det: Detector, img: np.ndarray, classes, verifier: Verifier | None, tile_scale: float, floor: float = FLOOR
) -> Detections:
    if classes is None and det.uav_classes is not None:  # as the pipeline: its other classes compete
        d = det.detect_uavs(img, confidence=floor, nms_iou=0.45, tile_scale=tile_scale)[0]
    else:
        d = det.detect(img, confidence=floor, classes=classes, nms_iou=0.45, tile_scale=tile_scale)
    if verifier is not None:  # P(UAV) of every box, carried through the replay's thresholds
        d.verify = verifier.score(img, d.boxes)
    return d


def load_clip(
    name: str,
    det: Detector,
    classes: list[int] | None,
    max_frames: int = 0,
    verifier: Verifier | None = None,
    tile_scale: float = 0.0,
) -> Clip:
    cls = splits.video_class(name)
    truth, objects, dets, shape = [], [], [], (0, 0)
    for img, box in _frames(name, max_frames):
        shape = img.shape[:2]
        truth.append(box if cls == "drone" else np.zeros((0, 4)))
        objects.append(box)
        dets.append(_detect(det, img, classes, verifier, tile_scale))
    return Clip(name, cls, truth, dets, shape, None if cls == "drone" else objects)


def mosaic_groups(names: list[str], k: int) -> list[list[str]]:
    """The clips of each class in groups of ``k`` x ``k`` (name order; a class's last group is
    filled up with its first clips, so some clips appear twice)."""
    out = []
    for cls in splits.CLASSES:
        own = [n for n in names if splits.video_class(n) == cls]
        for g in range(0, len(own), k * k):
            grp = own[g : g + k * k]
            out.append(grp + own[: k * k - len(grp)])
    return [g for g in out if len(g) == k * k]


def _load_composed(group, compose, name, det, classes, max_frames, verifier, tile_scale, floor) -> Clip:
    """The clips of ``group`` (one class), frame by frame, each set of their frames made into one
    frame by ``compose`` ([(frame, its boxes)] -> (frame, boxes)) and detected at ``floor``."""
    cls = splits.video_class(group[0])
    gens = [_frames(n, max_frames) for n in group]
    truth, objects, dets, shape = [], [], [], (0, 0)
    while True:
        items = [next(g, None) for g in gens]
        if any(x is None for x in items):
            break
        img, box = compose(items)
        shape = img.shape[:2]
        truth.append(box if cls == "drone" else np.zeros((0, 4)))
        objects.append(box)
        dets.append(_detect(det, img, classes, verifier, tile_scale, floor))
    return Clip(name, cls, truth, dets, shape, None if cls == "drone" else objects, views=len(group))


def load_mosaic(
    group: list[str],
    det: Detector,
    classes: list[int] | None,
    max_frames: int = 0,
    verifier: Verifier | None = None,
    tile_scale: float = 0.0,
    floor: float = FLOOR,
) -> Clip:
    """The clips of ``group`` (one class) side by side, k x k, frame by frame, as one clip of k
    times their width and height (each at the first clip's size): a wide high-resolution frame in
    which each UAV keeps the pixels it has in its clip. Detected at ``floor``: tiles are merged at
    the threshold they are detected at (uavtune.pipelines.neighbours.detector.merge_tiles), so the
    replay at the pipeline's own detection threshold is the pipeline's, and a sweep above it an
    approximation."""
    k = int(round(len(group) ** 0.5))

    def compose(items):
        h, w = items[0][0].shape[:2]
        mos = np.zeros((k * h, k * w, 3), np.uint8)
        boxes = []
        for j, (img, box) in enumerate(items):
            r, c = divmod(j, k)
            sx, sy = w / img.shape[1], h / img.shape[0]
            mos[r * h : (r + 1) * h, c * w : (c + 1) * w] = cv2.resize(img, (w, h)) if (sx, sy) != (1, 1) else img
            edges = (box + 0.5) * np.asarray([sx, sy, sx, sy])  # boxes: centres <-> edges
            boxes.append(edges + np.asarray([c * w, r * h, c * w, r * h], float) - 0.5)
        return mos, np.concatenate(boxes)

    name = f"{group[0]}+{len(group) - 1} ({k}x{k})"
    return _load_composed(group, compose, name, det, classes, max_frames, verifier, tile_scale, floor)


def load_far(
    group: list[str],
    det: Detector,
    classes: list[int] | None,
    max_frames: int = 0,
    verifier: Verifier | None = None,
    tile_scale: float = 0.0,
) -> Clip:
    """The clips of ``group`` (one class, k x k of them) each shrunk to 1/k and laid side by side in
    one frame of the first clip's size (uavtune.train.augment.far_view): the same drones, birds and
    aircraft as seen from k times farther, at the pixel size the detector works at."""
    from uavtune.train.augment import far_view

    k = int(round(len(group) ** 0.5))

    def compose(items):
        img, box = far_view([f for f, _ in items], [b + 0.5 for _, b in items], 1.0 / k)  # centres <-> edges
        return img, box - 0.5

    name = f"{group[0]}+{len(group) - 1} (1/{k})"
    return _load_composed(group, compose, name, det, classes, max_frames, verifier, tile_scale, FLOOR)


def replay(clip: Clip, params: dict) -> list[np.ndarray]:
    """The reported UAVs' boxes per frame: the pipeline on the clip's cached detections. A clip
    showing several (a mosaic, a far view) may hold as many UAVs a frame as they do: ``max_uavs``
    grows by their number, up to its declared maximum."""
    if clip.views > 1:
        spec = Neighbours.param_set().by_name["max_uavs"]
        own = int(params.get("max_uavs", spec.default))
        params = dict(params, max_uavs=min(own * clip.views, int(spec.max)))  # within its declared range
    queue = iter(clip.dets)
    p = Neighbours(params, Context(extra={"detector": lambda _img: next(queue)}))
    h, w = clip.shape
    blank = np.zeros((h, w, 3), np.uint8)
    out = []
    for i in range(len(clip.dets)):
        res = p.step(Frame(i, i / FPS, blank))
        out.append(np.asarray([t.box for t in res.tracks if t.seen], float).reshape(-1, 4))
    return out


def tally(clips: list[Clip], boxes_per_clip) -> dict:
    """Recall / precision on the drone clips (both rules) and false UAVs per frame per other class,
    of ``boxes_per_clip`` (per clip, the boxes of each frame), with the counts per clip."""
    acc = {"iou": [0, 0, 0], "centre": [0, 0, 0]}
    false = {c: [0, 0, 0] for c in splits.CLASSES if c != "drone"}  # boxes, frames, boxes on the labelled object
    per_clip = {}
    for c, rep in zip(clips, boxes_per_clip):
        if c.cls == "drone":
            k = {"iou": [0, 0, 0], "centre": [0, 0, 0]}
            for boxes, t in zip(rep, c.truth):
                for rule in k:
                    r = match(boxes, t, rule)
                    for j in range(3):
                        k[rule][j] += r[j]
                        acc[rule][j] += r[j]
            per_clip[c.name] = k["centre"]
        else:
            n = sum(len(b) for b in rep)
            on = sum(
                int(centre_hits(b, o).any(axis=1).sum()) for b, o in zip(rep, c.objects or []) if len(b) and len(o)
            )
            false[c.cls][0] += n
            false[c.cls][1] += len(rep) * c.views
            false[c.cls][2] += on
            per_clip[c.name] = [n, len(rep)]
    out = {}
    for rule, (tp, fp, fn) in acc.items():
        out[rule] = {"recall": tp / max(tp + fn, 1), "precision": tp / max(tp + fp, 1), "tp": tp, "fp": fp, "fn": fn}
    out["false_per_frame"] = {c: (n / f if f else None) for c, (n, f, _) in false.items()}
    # the share of them on the labelled bird / aircraft itself (by the centre rule); the rest is clutter
    out["false_on_object"] = {c: (on / n if n else None) for c, (n, _, on) in false.items()}
    out["per_clip"] = per_clip
    return out


def score(clips: list[Clip], params: dict) -> dict:
    """:func:`tally` of the UAVs the pipeline reports with ``params``."""
    return tally(clips, (replay(c, params) for c in clips))


#: the grid of the temporal rule and thresholds searched on the validation split (``--grid``)
GRID_CONFIDENCE = (0.3, 0.4, 0.5)
GRID_HITS = ((2, 0), (3, 5), (5, 8))  # (min_hits, confirm_window)
GRID_TRACK = (0.0, 0.4, 0.5, 0.6, 0.7)
#: with a verifier: its threshold, and fewer track scores (the grid stays about 10 minutes)
GRID_VERIFY = (0.0, 0.6, 0.7, 0.75, 0.8, 0.9)
GRID_TRACK_VERIFIED = (0.0, 0.4)
#: and the track statistic ``verify`` is compared with (uavtune.pipelines.neighbours.tracking)
GRID_VERIFY_STAT = ("mean", "median")
#: the app's settings are the grid point with the fewest false UAVs per frame (its worst class)
#: among those whose drone recall and precision (centre rule) both reach PICK_FLOOR; points within
#: PICK_TIE of that go to the one reporting soonest (fewest min_hits): a follower gets its leader
#: early, and the workbench, which re-runs a pipeline on the previous and the current frame after
#: a seek or a slider change, shows a UAV there at once with min_hits 2
PICK_FLOOR = 0.92
PICK_TIE = 0.01


def grid(clips: list[Clip], params: dict, verified: bool = False) -> list[dict]:
    rows = []
    for conf in GRID_CONFIDENCE:
        for mh, win in GRID_HITS:
            for tc in GRID_TRACK_VERIFIED if verified else GRID_TRACK:
                for vf, st in _verify_points(verified):
                    point = {"confidence": conf, "min_hits": mh, "confirm_window": win, "track_confidence": tc}
                    point.update(verify=vf, verify_stat=st)
                    r = score(clips, dict(params, **point))
                    rows.append({**point, **r})
                    _print(
                        f"  confidence {conf:.2f} min_hits {mh} window {win or mh} track_confidence {tc:.2f}"
                        + (f" verify {vf:.2f} ({st})" if verified else ""),
                        r,
                        True,
                    )
    return rows


def _verify_points(verified: bool) -> list[tuple[float, str]]:
    """(verify, verify_stat) of the grid: off once, then each threshold with each statistic."""
    if not verified:
        return [(0.0, "mean")]
    return [(vf, st) for vf in GRID_VERIFY for st in (GRID_VERIFY_STAT if vf else ("mean",))]


def pick(rows: list[dict]) -> dict | None:
    ok = [r for r in rows if min(r["centre"]["recall"], r["centre"]["precision"]) >= PICK_FLOOR]
    if not ok:
        return None

    def worst(r):
        return max(v for v in r["false_per_frame"].values() if v is not None)

    least = min(worst(r) for r in ok)
    near = [r for r in ok if worst(r) <= least + PICK_TIE]
    best = min(near, key=lambda r: (r["min_hits"], r["confirm_window"], round(worst(r), 4), -r["centre"]["recall"]))
    keys = ("confidence", "min_hits", "confirm_window", "track_confidence", "verify", "verify_stat")
    return {k: best[k] for k in keys if k in best}


def is_bundled(model: Path) -> bool:
    """Whether ``model`` is the bundled detector (the app then runs it with its own settings and
    its verifier)."""
    return Path(model).resolve() == default_model().resolve()


def app_params(model: Path) -> dict:
    """The settings the app runs this model with (uavtune.session), for the replay (an injected
    detector: the model itself is not loaded again)."""
    from uavtune import pipelines
    from uavtune.session import app_defaults

    p = app_defaults("neighbours") if is_bundled(model) else pipelines.get_pipeline("neighbours").param_set().defaults()
    p.pop("model", None)
    return p


def app_verifier(model: Path) -> Verifier | None:
    """The verifier the app runs behind this model: the bundled one behind the bundled detector."""
    return Verifier(default_verifier()) if is_bundled(model) and default_verifier().is_file() else None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m uavtune.benchmarks.detector_tracks", description=__doc__.split("\n\n")[0]
    )
    ap.add_argument("--split", default="test", choices=splits.SPLITS)
    ap.add_argument("--model", default=str(default_model()))
    ap.add_argument(
        "--verifier",
        help="the patch verifier behind the detector (default: the bundled one with the bundled detector)",
    )
    ap.add_argument("--no-verifier", action="store_true", help="the detector and tracker alone")
    ap.add_argument(
        "--verify-default",
        type=float,
        default=None,
        help="the verify threshold when the app's settings have none (another model with --verifier); "
        "default: the one the app runs its own detector and verifier at",
    )
    ap.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a neighbours parameter over the app's settings for the detector (repeatable), as uavtune run's",
    )
    ap.add_argument("--quick", action="store_true", help="the first 90 frames of every third clip")
    ap.add_argument(
        "--mosaic",
        type=int,
        default=1,
        metavar="K",
        help="show K x K clips of a class side by side in each frame (large frames, UAVs of the clips' pixel "
        "size; max_uavs grows K*K times); 1 = each clip alone",
    )
    ap.add_argument(
        "--far",
        type=int,
        default=1,
        metavar="K",
        help="show K x K clips of a class, each shrunk to 1/K, in a frame of a clip's size: every drone, bird "
        "and aircraft as seen from K times farther (max_uavs grows K*K times); 1 = each clip as filmed",
    )
    ap.add_argument("--grid", action="store_true", help="also sweep the temporal rule (min_hits, window, score)")
    ap.add_argument("--no-yolox", action="store_true", help="leave YOLOX-nano out")
    ap.add_argument("--only-yolox", action="store_true", help="YOLOX-nano alone (the reference, for another run)")
    ap.add_argument("--json")
    a = ap.parse_args(argv)
    from uavtune import pipelines
    from uavtune.pipelines.params import ParamError

    try:
        overrides = pipelines.get_pipeline("neighbours").param_set().parse_overrides(a.overrides)
    except ParamError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    for opt, k in (("--mosaic", a.mosaic), ("--far", a.far)):
        if not 1 <= k <= 6:
            print(f"error: {opt} {k}: expected 1 to 6 (clips per side)", file=sys.stderr)
            return 2
    if a.mosaic > 1 and a.far > 1:
        print("error: --mosaic and --far: expected one of them", file=sys.stderr)
        return 2
    names = splits.videos(a.split)
    if not names:
        print(f"no labelled clips in {DRONES}: set UAVTUNE_DATA", file=sys.stderr)
        return 2
    if a.quick:
        names = names[::3]
    verifier = Verifier(a.verifier) if a.verifier else app_verifier(Path(a.model))
    verifier = None if a.no_verifier else verifier
    if verifier is not None and f"--clips train+{a.split}" in verifier.note:
        print(f"note: {verifier.path} learnt from these clips ({a.split} split) too: its figures here are not held out")
    params = app_params(Path(a.model))
    params.update(overrides)
    if verifier is None:
        params["verify"] = 0.0
    elif not params.get("verify"):
        from uavtune.session import DEFAULT_FILE_PARAMS

        own = DEFAULT_FILE_PARAMS[("neighbours", "model")]["verify"]
        params["verify"] = float(own if a.verify_default is None else a.verify_default)
    models: dict[str, tuple[Detector, list[int] | None, dict]] = {
        "uav_detector": (Detector(a.model, threads=2), None, params)
    }
    if YOLOX.is_file() and not a.no_yolox:
        models["yolox_nano aeroplane"] = (Detector(YOLOX, threads=2), [4], {"classes": "4"})
    if a.only_yolox:
        models.pop("uav_detector")
    out: dict = {"split": a.split, "clips": names}
    t0 = time.time()
    for m, (det, classes, params) in models.items():
        ver = verifier if m == "uav_detector" else None
        ts = float(params.get("tile_scale", 0.0))
        k = max(a.mosaic, a.far)  # clips across a frame (the replay grows max_uavs by the k * k it shows)
        if a.far > 1:
            clips = [load_far(g, det, classes, 90 if a.quick else 0, ver, ts) for g in mosaic_groups(names, a.far)]
        elif a.mosaic > 1:
            groups = mosaic_groups(names, a.mosaic)
            q = pipelines.get_pipeline("neighbours").param_set().resolve(params)
            floor = min(float(q["confidence"]), float(q["low_confidence"]))  # what the pipeline detects at
            clips = [load_mosaic(g, det, classes, 90 if a.quick else 0, ver, ts, floor) for g in groups]
        else:
            clips = [load_clip(n, det, classes, 90 if a.quick else 0, ver, ts) for n in names]
        nfr = sum(len(c.dets) for c in clips)
        what = f"{len(clips)} mosaics of {k}x{k} clips" if k > 1 else f"{len(clips)} clips"
        what += f", each at 1/{k} of its size" if a.far > 1 else ""
        size = "x".join(map(str, clips[0].shape[::-1])) if clips else "-"
        print(f"\n{m}: {what} of the {a.split} split, {nfr} frames of {size} ({time.time() - t0:.0f} s)")
        if ver is not None:
            print(f"   verifier: {ver.describe()}")
        res = {"app": score(clips, params), "settings": params, "sweep": []}
        where = "the app's settings and --set" if a.overrides and m == "uav_detector" else "the app's settings"
        _print(f"{m} at {where} {_short(params)}", res["app"])
        base = float(params.get("confidence", 0.3))
        for conf in sorted({0.3, 0.35, 0.4, 0.45, 0.5, 0.6, base}):
            q = dict(params, confidence=conf)
            r = score(clips, q)
            res["sweep"].append({"confidence": conf, **{k: v for k, v in r.items() if k != "per_clip"}})
            _print(f"  confidence {conf:.2f}", r, brief=True)
        if ver is not None:  # the verifier's threshold at the app's other settings
            res["verify_sweep"] = []
            for vf in GRID_VERIFY:
                r = score(clips, dict(params, verify=vf))
                res["verify_sweep"].append({"verify": vf, **{k: v for k, v in r.items() if k != "per_clip"}})
                _print(f"  verify {vf:.2f}", r, brief=True)
        if a.grid and m == "uav_detector":
            res["grid"] = grid(clips, params, verified=ver is not None)
            best = pick(res["grid"])
            print(
                "  the pick (fewest false UAVs per frame, worst class, with drone recall and precision >= "
                f"{PICK_FLOOR} by the centre rule): " + (_short(best) if best else "none reaches the floor")
            )
            res["pick"] = best
        out[m] = res
        t0 = time.time()
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=2, default=float))
    return 0


def _short(p: dict) -> str:
    keys = ["confidence", "min_hits", "confirm_window", "track_confidence", "verify", "classes"]
    if p.get("verify") and p.get("verify_stat", "mean") != "mean":
        keys.append("verify_stat")
    if p.get("verify") and p.get("verify_hold_after"):
        keys += ["verify_hold_after", "verify_hold"]
    return "(" + ", ".join(f"{k} {p[k]}" for k in keys if k in p and p[k] not in ("", None)) + ")"


def _print(title: str, r: dict, brief: bool = False) -> None:
    c, i = r["centre"], r["iou"]
    fpf = r["false_per_frame"]
    fs = ", ".join(f"{k} {v:.3f}" for k, v in fpf.items() if v is not None)
    print(
        f"{title}: drones R {c['recall']:.3f} P {c['precision']:.3f} (centre rule; IoU 0.3: R {i['recall']:.3f} "
        f"P {i['precision']:.3f}); false UAVs per frame: {fs}"
    )
    if not brief:
        on = ", ".join(f"{k} {v:.0%}" for k, v in r.get("false_on_object", {}).items() if v is not None)
        print(f"   of the false UAVs, on the labelled bird / aircraft itself: {on or '(none)'}; the rest is clutter")
        worst = sorted(((v[1], k) for k, v in r["per_clip"].items() if k.startswith("V_DRONE")), reverse=True)[:3]
        print("   most false UAVs on drone clips: " + ", ".join(f"{k} ({n})" for n, k in worst))
        neg = sorted(((v[0] / max(v[1], 1), k) for k, v in r["per_clip"].items() if not k.startswith("V_DRONE")))
        top = ", ".join(f"{k} ({x:.2f})" for x, k in neg[::-1][:4])
        print(f"   most false UAVs per frame on the other clips: {top}")


if __name__ == "__main__":
    sys.exit(main())
