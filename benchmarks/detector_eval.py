"""Evaluation of the project's own UAV detector: generated held-out scenes, real videos, time.

Run with

    python -m uavtune.benchmarks.detector_eval [--model F.onnx] [--split test|val] [--quick] [--json OUT]

1. AP50 (VOC all-point) on generated held-out scenes (also AP at IoU 0.3 and the median size ratio of
   matched boxes, which tell finding from localising): uavtune.synth.formation at 640x480 with seeds and
   settings the training never draws (training scenes are 320x256 with seeds from
   ``scene_spec(seed, k)``); truth boxes in the image, less than half covered by a nearer neighbour
   and at least 6 x 4 px count; smaller or occluded ones are "ignore" (a detection on them is
   neither a hit nor a false alarm). Truth and detections are both in pixel-centre
   coordinates (truth_rows as cv2.projectPoints gives them; Letterbox.to_frame).
2. The test split of the CC0 clips of Svanström et al. (uavtune.train.splits; ``--split val`` for
   the split the app's settings are chosen on), every frame, for this model and for YOLOX-nano's
   class 4 "aeroplane" in the same run: the drone clips' recall and precision and the false UAVs
   per frame on the bird, aeroplane and helicopter clips, for the boxes the pipeline *reports*
   (tracked: uavtune.benchmarks.detector_tracks) and for single-frame detections, at the app's
   settings and as a confidence sweep; matched by the box centre inside the enlarged label (the
   rule the targets use: the labels are loose) and by IoU 0.3.
3. Time per frame end to end (pre-processing of the 640x512 frame, inference, decoding + NMS) at
   2 onnxruntime threads, median over frames after a warm-up; also through the whole pipeline step.
   Other load on the machine moves the times: compare numbers within one run.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from uavtune.benchmarks.detector_tracks import app_params, app_verifier, is_bundled, load_clip, score, tally
from uavtune.benchmarks.neighbours_ranging import formation_scenes
from uavtune.pipelines.base import Frame
from uavtune.pipelines.neighbours import Neighbours
from uavtune.pipelines.neighbours.detector import Detector, iou_matrix
from uavtune.resources import bundled_samples_dir, public_data_dir
from uavtune.synth.formation import FormationRenderer, FormationSpec, truth_rows
from uavtune.train import splits

DRONES = public_data_dir() / "drones" / "svanstrom"
YOLOX = public_data_dir() / "models" / "yolox_nano" / "yolox_nano.onnx"


def heldout_scenes(quick: bool) -> dict[str, FormationSpec]:
    """The neighbours benchmark's first four scenes from other seeds (9021-9024), and near UAVs at
    2-6 m (seed 9025) in place of its six crossing UAVs."""
    s = formation_scenes(45 if quick else 90, 9020)
    s["near 2-6 m"] = dataclasses.replace(
        s["far 15-40 m"], pitch_deg=2.0, above_m=(-1.0, 1.0), range_m=(2.0, 6.0), n_drones=3, seed=9025
    )
    return s


def average_precision(scores: np.ndarray, hits: np.ndarray, n_truth: int) -> float:
    if n_truth == 0:
        return float("nan")
    o = np.argsort(-scores, kind="stable")
    tp = np.cumsum(hits[o])
    fp = np.cumsum(~hits[o])
    rec = tp / n_truth
    prec = tp / np.maximum(tp + fp, 1e-9)
    mrec = np.concatenate([[0.0], rec, [1.0]])
    mpre = np.concatenate([[1.0], prec, [0.0]])
    for i in range(len(mpre) - 2, -1, -1):
        mpre[i] = max(mpre[i], mpre[i + 1])
    idx = np.flatnonzero(mrec[1:] != mrec[:-1])
    return float(np.sum((mrec[idx + 1] - mrec[idx]) * mpre[idx + 1]))


def match_frame(det_boxes, det_scores, truth, ignore, thr):
    """Greedy by score: (hit flags, counted flags) per detection; truth matched once."""
    hits = np.zeros(len(det_scores), bool)
    counted = np.ones(len(det_scores), bool)
    o = np.argsort(-det_scores, kind="stable")
    used = np.zeros(len(truth), bool)
    it = iou_matrix(det_boxes, truth) if len(truth) else np.zeros((len(det_scores), 0))
    ii = iou_matrix(det_boxes, ignore) if len(ignore) else np.zeros((len(det_scores), 0))
    for d in o:
        if it.shape[1]:
            cand = np.where(used, -1.0, it[d])
            j = int(np.argmax(cand))
            if cand[j] >= thr:
                used[j] = True
                hits[d] = True
                continue
        if ii.shape[1] and ii[d].max() >= thr:
            counted[d] = False
    return hits, counted


def eval_generated(det: Detector, quick: bool, step: int = 5) -> dict:
    """Per scene and over all: AP50, AP at IoU 0.3 (finding vs localising), and the size bias: the
    median predicted / true width and height of the truth boxes' best detection (score >= 0.2,
    IoU >= 0.3)."""
    out = {}
    acc: dict[float, list] = {0.5: [[], [], 0], 0.3: [[], [], 0]}
    ratios_all: list = []
    for name, spec in heldout_scenes(quick).items():
        ren = FormationRenderer(spec)
        sc: dict[float, list] = {0.5: [[], [], 0], 0.3: [[], [], 0]}
        ratios = []
        for i in range(0, spec.n_frames, step):
            img = ren.render(i)
            good, ign = [], []
            for q in truth_rows(ren.scene, i):
                if q["x1"] is None:
                    continue
                b = [q["x1"], q["y1"], q["x2"], q["y2"]]  # pixel centres, as the detector's boxes
                (good if (q["occluded"] < 0.5 and b[2] - b[0] >= 6 and b[3] - b[1] >= 4) else ign).append(b)
            d = det.detect_uavs(img, confidence=0.01, nms_iou=0.45)[0]  # the UAV class(es), as the pipeline
            G, I = np.asarray(good).reshape(-1, 4), np.asarray(ign).reshape(-1, 4)
            for thr, v in sc.items():
                h, c = match_frame(d.boxes, d.scores, G, I, thr)
                v[0].append(d.scores[c])
                v[1].append(h[c])
                v[2] += len(G)
            conf = d.scores >= 0.2
            if len(G) and conf.any():
                B = d.boxes[conf]
                m = iou_matrix(G, B)
                for g in np.flatnonzero(m.max(1) >= 0.3):
                    b = B[int(np.argmax(m[g]))]
                    ratios.append(((b[2] - b[0]) / (G[g, 2] - G[g, 0]), (b[3] - b[1]) / (G[g, 3] - G[g, 1])))
        row = {"truth": sc[0.5][2]}
        for thr, v in sc.items():
            s_, h_ = np.concatenate(v[0]), np.concatenate(v[1])
            row["AP50" if thr == 0.5 else "AP30"] = average_precision(s_, h_, v[2])
            acc[thr][0].append(s_)
            acc[thr][1].append(h_)
            acc[thr][2] += v[2]
        r = np.asarray(ratios).reshape(-1, 2)
        row["size_ratio_wh"] = [float(x) for x in np.median(r, 0)] if len(r) else [float("nan")] * 2
        ratios_all += ratios
        out[name] = row
    r = np.asarray(ratios_all).reshape(-1, 2)
    out["all"] = {
        "AP50": average_precision(np.concatenate(acc[0.5][0]), np.concatenate(acc[0.5][1]), acc[0.5][2]),
        "AP30": average_precision(np.concatenate(acc[0.3][0]), np.concatenate(acc[0.3][1]), acc[0.3][2]),
        "truth": acc[0.5][2],
        "size_ratio_wh": [float(x) for x in np.median(r, 0)] if len(r) else [float("nan")] * 2,
    }
    return out


#: confidence thresholds of the sweeps (the app's choice for the shipped model: uavtune.session)
SWEEP = (0.3, 0.35, 0.4, 0.45, 0.5, 0.6)


def frame_scores(clips, conf: float) -> dict:
    """Single-frame detections (no tracker) at ``conf``, tallied as the reported UAVs are
    (detector_tracks.tally)."""
    r = tally(clips, ([d.boxes[d.scores >= conf] for d in c.dets] for c in clips))
    r.pop("per_clip")
    return r


def eval_real(models: dict, split: str, quick: bool) -> dict:
    """Per model: the clips of ``split`` with their cached detections, scored frame by frame and
    through the pipeline's tracker (detector_tracks), at the app's settings and as a sweep."""
    names = splits.videos(split)
    if quick:
        names = names[::3]
    res = {}
    for m, (det, classes, params) in models.items():
        t = time.time()
        ver = app_verifier(Path(det.path)) if float(params.get("verify", 0.0)) > 0 else None
        if ver is None:  # no verifier file: the figures are the detector's and tracker's alone, and say so
            params = dict(params, verify=0.0)
        clips = [load_clip(n, det, classes, 90 if quick else 0, ver) for n in names]
        conf = float(params.get("confidence", 0.3))
        res[m] = {
            "settings": params,
            "frames": sum(len(c.dets) for c in clips),
            "clips": len(clips),
            "single_frame": {f"{q:g}": frame_scores(clips, q) for q in sorted({*SWEEP, conf})},
            "tracked": {
                f"{q:g}": _drop_clips(score(clips, dict(params, confidence=q))) for q in sorted({*SWEEP, conf})
            },
            "seconds": time.time() - t,
        }
    return res


def _drop_clips(r: dict) -> dict:
    return {k: v for k, v in r.items() if k != "per_clip"}


#: the clip the timings run on, and what stands in for it without the public data
TIMING_CLIP = "V_DRONE_002"


def _timing_frames(n: int) -> tuple[list[np.ndarray], str]:
    """The first ``n`` frames of the clip the timings run on (640x512) and its name; without the
    public data, a generated flight of the same size (UAVs against the sky) in its place."""
    path = DRONES / "videos" / f"{TIMING_CLIP}.mp4"
    frames = []
    if path.is_file():
        cap = cv2.VideoCapture(str(path))
        while len(frames) < n:
            ok, img = cap.read()
            if not ok:
                break
            frames.append(img)
        cap.release()
    if frames:
        return frames, TIMING_CLIP
    spec = dataclasses.replace(formation_scenes(n, 9030)["sky 4-15 m"], height=512, n_frames=n)
    ren = FormationRenderer(spec)
    return [ren.render(i) for i in range(n)], f"a generated flight (no {path})"


def _app_step_params(model: Path) -> dict:
    """The pipeline's settings as the app runs ``model`` (with the bundled detector: its verifier
    and tile_scale), on 2 threads."""
    from uavtune.session import app_defaults, with_default_files

    params = with_default_files("neighbours", app_defaults("neighbours")) if is_bundled(model) else {}
    params.update(model=str(model), threads=2)
    return params


def timing(model: Path, n: int = 150) -> dict:
    frames, source = _timing_frames(n)
    det = Detector(model, threads=2)
    for f in frames[:10]:
        det.detect(f, confidence=0.3)
    t_det = []
    for f in frames:
        t = time.perf_counter()
        det.detect_uavs(f, confidence=0.1, nms_iou=0.45)
        t_det.append(time.perf_counter() - t)
    # the whole step at the app's settings for this model (with the bundled detector: its verifier
    # on), and beside it, frame by frame in the same loop, the same without the verifier and the
    # same ranging from the box instead of the UAV's outline
    params = _app_step_params(model)
    p = Neighbours(params)
    p_off = Neighbours(dict(params, verify=0.0))
    p_box = Neighbours(dict(params, range_from="box"))
    t_pipe, t_off, t_box, n_verified = [], [], [], 0
    for i, f in enumerate(frames):
        t = time.perf_counter()
        res = p.step(Frame(i, i / 30.0, f))
        t_pipe.append(time.perf_counter() - t)
        t = time.perf_counter()
        p_off.step(Frame(i, i / 30.0, f))
        t_off.append(time.perf_counter() - t)
        t = time.perf_counter()
        p_box.step(Frame(i, i / 30.0, f))
        t_box.append(time.perf_counter() - t)
        v = res.detections.verify
        n_verified += int(np.isfinite(v).sum()) if v is not None else 0
    md, mp = float(np.median(t_det[5:])) * 1e3, float(np.median(t_pipe[5:])) * 1e3
    mo, mb = float(np.median(t_off[5:])) * 1e3, float(np.median(t_box[5:])) * 1e3
    return {
        "detector_ms": md,
        "detector_fps": 1e3 / md,
        "pipeline_ms": mp,
        "pipeline_fps": 1e3 / mp,
        "verify": float(params.get("verify", 0.0)),
        "pipeline_without_verifier_ms": mo,
        "range_from": p.params["range_from"],
        "pipeline_range_from_box_ms": mb,
        "verified_boxes_per_frame": n_verified / max(len(frames), 1),
        "frame": f"{frames[0].shape[1]}x{frames[0].shape[0]}",
        "source": source,
        "threads": 2,
    }


def timing_large(model: Path, n: int = 40, k: int = 3) -> dict:
    """The whole pipeline step on a frame k x k times as large (a clip's frame repeated side by
    side: 1920x1536 for k = 3) at the app's tile_scale, and in one pass, frame by frame in the same
    loop (medians; the machine's load moves both alike)."""
    frames = [np.tile(img, (k, k, 1)) for img in _timing_frames(n)[0]]
    params = _app_step_params(model)
    scale = float(params.get("tile_scale", 0.0)) or 2.0
    tiled, one = Neighbours(dict(params, tile_scale=scale)), Neighbours(dict(params, tile_scale=0.0))
    t_tiled, t_one, n_tiles = [], [], 0
    for i, f in enumerate(frames):
        t = time.perf_counter()
        n_tiles = tiled.step(Frame(i, i / 30.0, f)).tiles
        t_tiled.append(time.perf_counter() - t)
        t = time.perf_counter()
        one.step(Frame(i, i / 30.0, f))
        t_one.append(time.perf_counter() - t)
    mt, mo = float(np.median(t_tiled[3:])) * 1e3, float(np.median(t_one[3:])) * 1e3
    h, w = frames[0].shape[:2] if frames else (0, 0)
    return {"frame": f"{w}x{h}", "tile_scale": scale, "tiles": n_tiles, "tiled_ms": mt, "one_pass_ms": mo}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--model", default=str(bundled_samples_dir() / "uav_detector.onnx"))
    ap.add_argument("--quick", action="store_true")
    ap.add_argument(
        "--split", default="test", choices=splits.SPLITS, help="the CC0 clips scored (uavtune.train.splits)"
    )
    ap.add_argument("--no-yolox", action="store_true", help="leave YOLOX-nano out of the real clips")
    ap.add_argument("--json")
    a = ap.parse_args(argv)
    det = Detector(a.model, threads=2)
    print(det.describe())
    out = {"model": a.model}
    t = time.time()
    out["generated"] = g = eval_generated(det, a.quick)
    print(
        f"\n1. generated held-out scenes ({time.time() - t:.0f} s): AP50; AP at IoU 0.3; size bias = median "
        f"predicted / true width, height of matched boxes"
    )
    for k, v in g.items():
        w, h = v["size_ratio_wh"]
        print(
            f"   {k:26s} AP50 {v['AP50']:.3f}  ({v['truth']} truth boxes)   AP30 {v['AP30']:.3f}   "
            f"size x{w:.2f} / x{h:.2f}"
        )
    if not (DRONES / "labels").is_dir():
        print(f"\n2. the CC0 clips: skipped, no labelled clips in {DRONES} (set UAVTUNE_DATA to the data folder)")
    else:
        t = time.time()
        models = {"uav_detector": (det, None, app_params(Path(a.model)))}
        if YOLOX.is_file() and not a.no_yolox:
            models["yolox_nano aeroplane"] = (Detector(YOLOX, threads=2), [4], {"classes": "4"})
        out["real"] = r = eval_real(models, a.split, a.quick)
        print(
            f"\n2. the {a.split} split of the CC0 clips ({time.time() - t:.0f} s): drone clips recall / precision "
            "(centre rule; IoU 0.3 in brackets), clips without a drone: false UAVs per frame"
        )
        for m, q in r.items():
            conf = float(q["settings"].get("confidence", 0.3))
            print(f"   {m}: {q['clips']} clips, {q['frames']} frames; app settings {q['settings']}")
            for kind in ("tracked", "single_frame"):
                for c, v in q[kind].items():
                    ce, io = v["centre"], v["iou"]
                    fpf = ", ".join(f"{k} {x:.3f}" for k, x in v["false_per_frame"].items() if x is not None)
                    mark = " <- app" if abs(float(c) - conf) < 1e-9 else ""
                    print(
                        f"     {kind:12s} confidence {float(c):.2f}: R {ce['recall']:.3f} P {ce['precision']:.3f} "
                        f"(IoU: R {io['recall']:.3f} P {io['precision']:.3f}); false per frame {fpf}{mark}"
                    )
    out["timing"] = tm = timing(Path(a.model))
    print(
        f"\n3. time per {tm['frame']} frame of {tm['source']}, 2 threads: detector end to end "
        f"{tm['detector_ms']:.2f} ms "
        f"({tm['detector_fps']:.0f} fps); whole pipeline step {tm['pipeline_ms']:.2f} ms "
        f"({tm['pipeline_fps']:.0f} fps; verify {tm['verify']:g}, {tm['verified_boxes_per_frame']:.1f} boxes "
        f"verified per frame; without the verifier {tm['pipeline_without_verifier_ms']:.2f} ms, "
        f"x{tm['pipeline_ms'] / tm['pipeline_without_verifier_ms']:.2f}; range_from {tm['range_from']}, from the box "
        f"{tm['pipeline_range_from_box_ms']:.2f} ms, x{tm['pipeline_ms'] / tm['pipeline_range_from_box_ms']:.2f})"
    )
    out["timing_large"] = tl = timing_large(Path(a.model))
    print(
        f"4. time per {tl['frame']} frame (a clip's frame 3 x 3), whole pipeline step: {tl['tiled_ms']:.1f} ms in "
        f"{tl['tiles']} tiles and the whole frame (tile_scale {tl['tile_scale']:g}, "
        f"{1e3 / tl['tiled_ms']:.0f} fps), {tl['one_pass_ms']:.1f} ms in one pass "
        f"(x{tl['tiled_ms'] / tl['one_pass_ms']:.1f})"
    )
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=2, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
